# Conda environment of the CT pilot's rules: bonepipe's (envs/bonepipe.yaml) plus XCIST, which
# ct.post-deploy.sh installs (its source package needs its build scripts fixed first).
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python =3.11
  - pip
  - tqdm
  - numpy >=1.26
  - scipy >=1.11
  - pandas >=2.0
  - trimesh >=4.0
  - pyvista >=0.45
  - nibabel >=5.0
  - scikit-image >=0.22
  - matplotlib-base >=3.7
  - pyyaml
  - make
  - cxx-compiler
  - jsonschema >=4
  - pykdtree >=1.3
  - numba >=0.59
  - pip:
      - manifold3d>=3.0
      - pymeshlab>=2023.12
      - finufft>=2.2
      - edt>=2.3
      - connected-components-3d>=3.12
      - embreex>=4.3
      - libigl>=2.5
