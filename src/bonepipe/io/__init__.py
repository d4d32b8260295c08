"""Every file format bonepipe reads or writes, in one place.

- :mod:`bonepipe.io.files`: the one atomic writer, JSON, NumPy archives;
- :mod:`bonepipe.io.ply`: binary PLY straight to and from arrays (NumPy only);
- :mod:`bonepipe.io.mesh`: surfaces in STL, PLY or OBJ, in millimetres;
- :mod:`bonepipe.io.nifti`: label volumes as NIfTI-1.
"""
