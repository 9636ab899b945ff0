"""The controller studied offline: closed-loop scenarios, plants, steady speeds, reports.

`analyze control` runs them in one process with the controller's ROS-free core. May import:
core/, control/, bag/, and studies/. Must not import: nodes/, bench/, tools/.
"""
