"""The package's layout is its architecture: imports flow one way.

- a stage (``bonepipe.stages.*``) imports shared libraries only, never another stage;
- a library module (everything else but the CLI and ``bonepipe.pipeline``, which
  compose stages) never imports a stage or the CLI;
- the libraries' imports have no cycle;
- what the Snakefile imports to wire the rules (config, the memory model, the PLY
  header reader) loads no mesh library.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "bonepipe"
STAGE_ORDER = tuple(
    "prepare centreline field iso clip repair thin tune assemble voxelize validate aggregate validation render figures benchmarks"
    " density_scan calibrate ctphantom ctsim ctmorph ctreport".split()
)


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> set[str]:
    """Every bonepipe module ``path`` imports, at any depth of the file (lazy imports too)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("bonepipe")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("bonepipe"):
                out.add(target)
                # "from .pkg import module" imports the module too
                out |= {
                    f"{target}.{a.name}"
                    for a in node.names
                    if (SRC / f"{target}.{a.name}".replace(".", "/")).with_suffix(".py").exists()
                }
    return out


MODULES = {module_name(p): imported_modules(p) for p in PACKAGE.rglob("*.py")}


def is_stage(name: str) -> bool:
    return name.startswith("bonepipe.stages.")


def test_every_rule_has_its_stage_module():
    stages = {n.rsplit(".", 1)[1] for n in MODULES if is_stage(n)}
    assert stages == set(STAGE_ORDER)


def test_a_stage_imports_no_other_stage_nor_the_cli():
    for name, imports in MODULES.items():
        if is_stage(name):
            bad = {i for i in imports if is_stage(i) or i == "bonepipe.cli"}
            assert not bad, f"{name} imports {sorted(bad)}"


def test_no_module_imported_by_a_module_of_an_earlier_stage():
    # the wording, checked on its own: a stage never reaches a later one
    for name, imports in MODULES.items():
        if is_stage(name):
            here = STAGE_ORDER.index(name.rsplit(".", 1)[1])
            for i in imports:
                if is_stage(i):
                    assert STAGE_ORDER.index(i.rsplit(".", 1)[1]) < here, (name, i)


def test_a_library_never_imports_a_stage_or_the_cli():
    for name, imports in MODULES.items():
        if not is_stage(name) and name not in ("bonepipe.cli", "bonepipe.pipeline", "bonepipe.stages"):
            bad = {i for i in imports if i.startswith("bonepipe.stages") or i == "bonepipe.cli"}
            assert not bad, f"library {name} imports {sorted(bad)}"


def test_library_imports_have_no_cycle():
    graph = {
        n: {i for i in imps if i in MODULES and i != n and not is_stage(i)}
        for n, imps in MODULES.items()
        if not is_stage(n) and n not in ("bonepipe.cli", "bonepipe.pipeline")
    }
    state = {}

    def visit(n, path):
        state[n] = "open"
        for m in graph.get(n, ()):
            if state.get(m) == "open":
                pytest.fail(f"import cycle: {' -> '.join([*path, n, m])}")
            if m not in state:
                visit(m, [*path, n])
        state[n] = "done"

    for n in graph:
        if n not in state:
            visit(n, [])


def test_what_the_snakefile_imports_loads_no_mesh_library():
    code = (
        f"import sys; sys.path.insert(0, {str(SRC)!r}); "
        "import bonepipe.config, bonepipe.resources.model, bonepipe.io.ply, bonepipe.phantom.names; "
        "heavy = [m for m in ('trimesh', 'pymeshlab', 'manifold3d', 'pyvista', 'vtk', 'scipy') if m in sys.modules]; "
        "print(heavy); sys.exit(1 if heavy else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_numba_is_imported_by_a_kernels_first_call_only():
    # the stages import modules holding kernels; numba's import is paid where one runs
    code = (
        f"import sys; sys.path.insert(0, {str(SRC)!r}); "
        "import numpy as np, bonepipe.cli, bonepipe.stages.thin, bonepipe.stages.validate; "
        "before = 'numba' in sys.modules; "
        "from bonepipe.mesh.topology import face_components; "
        "labels = face_components(np.array([[0, 1, 2], [3, 4, 5], [2, 6, 7]]), 8); "
        "print(before, 'numba' in sys.modules, labels.tolist()); "
        "sys.exit(0 if (not before and 'numba' in sys.modules and labels.tolist() == [0, 1, 0]) else 1)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_every_public_function_has_a_numpy_docstring_and_type_hints():
    problems = []
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in tree.body:
            if not isinstance(node, ast.FunctionDef) or node.name.startswith("_"):
                continue
            where = f"{module_name(path)}.{node.name}"
            doc = ast.get_docstring(node)
            if not doc:
                problems.append(f"{where}: no docstring")
            args = [a for a in node.args.args + node.args.kwonlyargs if a.arg not in ("self", "cls")]
            if node.returns is None or any(a.annotation is None for a in args):
                problems.append(f"{where}: missing type hints")
            if path.name == "cli.py" and node.name.startswith("cmd_"):
                continue  # a subcommand handler: one line says which rule
            if len(args) >= 2 and "Parameters\n---" not in (doc or ""):
                problems.append(f"{where}: no Parameters section")
            returns = not (isinstance(node.returns, ast.Constant) and node.returns.value is None)
            if returns and "Returns\n---" not in (doc or ""):
                problems.append(f"{where}: no Returns section")
    assert not problems, "\n".join(problems)


def test_each_stage_has_one_documented_public_entry_point():
    for path in (PACKAGE / "stages").glob("*.py"):
        if path.name == "__init__.py":
            continue
        tree = ast.parse(path.read_text())
        public = [n.name for n in tree.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("_")]
        assert len(public) == 1, (path.name, public)
        entry = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == public[0])
        doc = ast.get_docstring(entry)
        assert "Parameters\n----------" in doc, path.name
        returns_none = isinstance(entry.returns, ast.Constant) and entry.returns.value is None
        assert returns_none or "Returns\n-------" in doc, path.name
