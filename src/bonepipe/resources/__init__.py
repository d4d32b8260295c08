"""The memory model of the rules (``mem_mb``): estimates (model, NumPy only, imported by the
Snakefile) and the shape measures of a bone it needs (shape, computed by the ``shape`` rule)."""
