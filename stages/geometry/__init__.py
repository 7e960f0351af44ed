"""Geometry library: rotation representations (``rotations``) and kinematic trees (``kinematics``).

Plain numpy (torch and kornia imported lazily); no engine (``pipeline``) and no CLI imports.
"""
