"""Control: estimator, controller plugins, trajectories and design analysis.

A subpackage of ``ballplate`` (not a top-level ``control/``) so that it never
shadows python-control's own ``control`` module.
"""
