"""The house plan: one installed name (tsim), no import cycle, readers free of the solver's weight."""

import ast
import importlib.util
import os
import subprocess
import sys
import sysconfig
from importlib.metadata import distributions
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# the folders of the layers, installed as subpackages of tsim (pyproject.toml, package-dir)
LAYERS = {
    "tsim": ROOT / "tsim",
    "tsim.sim": ROOT / "sim",
    "tsim.record": ROOT / "record",
    "tsim.analyze": ROOT / "analyze",
}


def _run(code: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


def test_the_distribution_installs_tsim_alone() -> None:
    """No generic top-level name (sim, record, analyze) in site-packages: the installed
    distribution's top-level names, and an editable install's import mapping, are tsim's."""
    # the one in site-packages: setuptools leaves a tsim.egg-info in the source tree too
    site = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    dist = next(iter(distributions(name="tsim", path=site)))
    top = (dist.read_text("top_level.txt") or "").split()
    assert top in ([], ["tsim"]), top
    finders = [
        f for f in dist.files or () if f.name.startswith("__editable__") and f.name.endswith("_finder.py")
    ]
    names: set[str] = set(top)
    for f in finders:  # an editable install maps module names to folders of the source tree
        spec = importlib.util.spec_from_file_location("_tsim_editable_finder", f.locate())
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        names |= set(mod.MAPPING) | set(getattr(mod, "NAMESPACES", {}))
    for f in dist.files or ():  # a regular install: what it puts at the top of site-packages
        top_part = f.parts[0]
        if (
            top_part == ".."
            or top_part.endswith(".dist-info")
            or top_part.startswith(("__editable__", "__pycache__"))
        ):
            continue  # the console script, the metadata, the editable hooks (read above)
        names.add(top_part if len(f.parts) > 1 else Path(top_part).stem)
    names.discard("")
    assert names, "found nothing the distribution installs"
    assert all(n == "tsim" or n.startswith("tsim.") for n in names), sorted(names)


def test_tsim_sim_imports_from_any_folder_and_is_not_shadowed(tmp_path: Path) -> None:
    # a user's working directory with folders of the generic names: they must not be picked up
    for name in ("sim", "record", "analyze"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(
            f"raise ImportError('the user folder {name}/ was imported')\n"
        )
    code = (
        "import importlib.util, tsim.sim.solver, tsim.record.reader, tsim.analyze.pipeline\n"
        "print(tsim.sim.solver.__file__)\n"
        "print([n for n in ('sim', 'record', 'analyze') if n in __import__('sys').modules])\n"
    )
    p = _run(code, tmp_path)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert Path(lines[0]).resolve().is_relative_to((ROOT / "sim").resolve()) or "site-packages" in lines[0]
    assert lines[1] == "[]"
    # and from a folder without them, the generic names are not importable at all
    empty = tmp_path / "empty"
    empty.mkdir()
    p = _run(
        "import importlib.util as u; print([n for n in ('sim', 'record', 'analyze') if u.find_spec(n)])",
        empty,
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"


def _modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in LAYERS.items():
        for f in folder.rglob("*.py"):
            rel = f.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([pkg, *parts])] = f
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The tsim modules that module `name` imports anywhere in its text (functions included)."""
    out = set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".")
                anchor = anchor[: len(anchor) - node.level + (1 if is_pkg else 0)]
                base = ".".join([*anchor, *([base] if base else [])])
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            # the deepest tsim module named (`from tsim.sim import solver` imports tsim.sim.solver)
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def test_no_import_cycle() -> None:
    mods = _modules()
    graph = {m: _imports(m, p, set(mods)) for m, p in mods.items()}
    # a package's __init__ is imported by each of its modules: only an edge back into a module
    # makes a cycle, so leave out the edges to packages (they hold no code of ours but docstrings)
    pkgs = {m for m, p in mods.items() if p.name == "__init__.py"}
    for m in graph:
        graph[m] -= pkgs
    cycles = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n) :] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)
    # and the layers stand on each other in one direction: sim imports nothing of the others
    for m, deps in graph.items():
        if m.startswith("tsim.sim"):
            assert all(d.startswith("tsim.sim") or d == "tsim" for d in deps), (m, deps)
        if m.startswith("tsim.analyze"):
            assert not any(d.startswith("tsim.cli") for d in deps), (m, deps)


@pytest.mark.parametrize("layer", ["tsim.analyze", "tsim.record.reader"])
def test_readers_import_neither_numba_nor_pybullet(layer: str, tmp_path: Path) -> None:
    """Replaying a recording needs no compiler and no physics engine: every analyze module and
    the recording reader load without numba or pybullet."""
    mods = sorted(m for m in _modules() if m == layer or m.startswith(layer + "."))
    code = (
        "import importlib, sys\n"
        f"for m in {mods!r}: importlib.import_module(m)\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'numba', 'pybullet', 'llvmlite'}))\n"
    )
    p = _run(code, tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]", (mods, p.stdout)


def test_the_domains_faces_are_one_table() -> None:
    # sim.faces is the one encoding of the wall faces: their numbers, names, axes and sides. The
    # kernels' jitted helpers derive a face's axis and side from its number by arithmetic, and
    # Bullet's wall boxes come in an order of their own: both must agree with the table.
    from tsim.sim.bullet_coupling import _WALL_FACE_OF_BOX
    from tsim.sim.faces import FACE, FACES, SIDE_FACES, WALL_FACES, WallFace
    from tsim.sim.rigid import RigidWorld
    from tsim.sim.scene import INFLOW_FACES
    from tsim.sim.sph.boundary import _face_axis, _is_lower

    assert [f.number for f in FACES] == list(WallFace)
    assert WALL_FACES == ("x-", "x+", "y-", "y+", "floor") and INFLOW_FACES == SIDE_FACES == WALL_FACES[:4]
    for f in FACES:
        assert _face_axis.py_func(int(f.number)) == f.axis
        assert _is_lower.py_func(int(f.number)) == f.lower
        assert sorted((*f.in_plane, f.axis)) == [0, 1, 2]
    assert [WALL_FACES[k] for k in _WALL_FACE_OF_BOX] == list(RigidWorld.WALL_BOX_ORDER)
    assert FACE["x+"].inward == -1.0 and FACE["floor"].inward == 1.0
