"""Morphometry: exact mesh metrics (mesh), BoneJ-equivalent voxel metrics (voxel), and
the comparison with the reference paper's empirical ranges (targets)."""
