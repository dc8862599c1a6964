"""Finite elements: meshes, the UFL forms of (W), modes, thickness coordinates, the
full model's generalized-alpha problem and Newton, and every DOLFINx-version-specific call."""
