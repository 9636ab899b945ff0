"""The programs a user starts: rotor-impact-twin and the console entry points.

Every console script goes through entry_points, so that a Ctrl-C while a tool loads ends it
cleanly. May import: every folder. Must not import: nothing; no other folder imports tools/.
"""
