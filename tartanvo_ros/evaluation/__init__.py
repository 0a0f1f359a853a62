"""Trajectory evaluation: file formats, association, metrics (ATE, RPE, KITTI), reports and plots.

Pure maths lives in :mod:`.metrics`; file formats in :mod:`.io`; :func:`.evaluate.evaluate` ties them together.
"""
