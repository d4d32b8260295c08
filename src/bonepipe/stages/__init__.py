"""One module per rule, each with one public entry point that takes meshes and arrays and
explicit parameters and returns results; ``bonepipe.cli`` reads and writes the files.

A stage imports the shared libraries (``bonepipe.mesh``, ``bonepipe.io``,
``bonepipe.randomfield``, ``bonepipe.morphometry``, ...), never another stage
(``tests/test_architecture.py``). Order of the rules: torso (``bonepipe.phantom``),
prepare, shape (``bonepipe.resources.shape``), field, iso, clip, repair, thin,
assemble, voxelize, validate, aggregate, validation, render, figures, benchmarks.
"""
