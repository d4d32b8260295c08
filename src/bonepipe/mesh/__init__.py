"""Mesh algorithms shared by the stages (a module here never imports a stage).

measure (volumes, areas, normals), topology (edges, components, genus), holes
(loops, least-area filling), convert (trimesh <-> manifold3d, PyMeshLab, VTK),
intersect (self-intersections), repair, offset (inner cortical surface),
boolean (Booleans in a band), sdf (shape diameter), contour (marching cubes),
rasterize (voxel masks, surfaces in boxes), memory (freeing dropped meshes).
"""
