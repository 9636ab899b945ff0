"""Offline work: the paper's studies, the batch runner, figures, recordings, calibration.

studies/control/ holds the controller's closed-loop scenarios, plants and reports (`analyze
control`). May import: core/, interface/, control/, bag/, shadow/. Must not import: nodes/,
bench/, tools/ (a study that needs the real twin starts it as a process).
"""
