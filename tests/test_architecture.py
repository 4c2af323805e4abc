"""The shape of the package: layers, no cycles, no private names across modules, a cheap import.

docs/architecture.md describes the layers; these tests keep the code and that page true.
"""

from __future__ import annotations

import ast
import statistics
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "epipolar"


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(path: Path, module: str) -> list[tuple[str, list[str], int]]:
    """(imported module, names, line) of every import in a file, relative ones resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append((target, [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.Import):
            out.extend((a.name, [], node.lineno) for a in node.names)
    return out


def test_import_linter_layers_are_kept():
    exe = Path(sys.executable).with_name("lint-imports")
    if not exe.exists():
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    done = subprocess.run([str(exe), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]


def test_no_import_cycles_between_modules():
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for target, names, _ in _imports(path, name):
            for cand in [f"{target}.{n}" for n in names] + [target]:
                if cand in mods and cand != name:
                    graph[name].add(cand)
                    break
    # a package's __init__ importing its own children lazily is not a cycle: stubs only
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    assert cycles == []


def _private_imports(files: list[Path]) -> list[str]:
    found = []
    mods = _modules()
    for path in files:
        module = ".".join(path.relative_to(SRC.parent).with_suffix("").parts) if SRC in path.parents else path.stem
        tree = ast.parse(path.read_text(encoding="utf-8"))
        aliases = {}  # local name -> epipolar module it is bound to
        for target, names, line in _imports(path, module):
            if not target.startswith("epipolar"):
                continue
            for n in names:
                if n.startswith("_") and not n.startswith("__"):
                    found.append(f"{path.relative_to(ROOT)}:{line}: from {target} import {n}")
                if f"{target}.{n}" in mods:
                    aliases[n] = f"{target}.{n}"
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                    and node.attr.startswith("_") and not node.attr.startswith("__")):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value.id}.{node.attr}")
            if (isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.startswith("epipolar.")
                    and node.value.split(".")[1] != "_compat"
                    and any(part.startswith("_") and not part.startswith("__") for part in node.value.split(".")[1:])):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value!r}")
    return found


def test_no_private_name_crosses_a_module():
    files = sorted(SRC.rglob("*.py")) + sorted((ROOT / "tests").glob("*.py")) + sorted((ROOT / "bench").glob("*.py"))
    assert _private_imports(files) == []


#: The calibration records; a stage takes them through the setups (calibration.setups), not by asking their type.
RECORDS = {"MonoCalibration", "StereoCalibration", "ArrayCalibration"}


def _record_type_tests(path: Path) -> list[str]:
    """``isinstance(x, R)`` (or a tuple holding R) for a calibration record R, as ``file:line``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "isinstance" \
                and len(node.args) == 2:
            kinds = node.args[1].elts if isinstance(node.args[1], ast.Tuple) else [node.args[1]]
            if any(isinstance(k, ast.Name) and k.id in RECORDS for k in kinds):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return found


def test_only_the_setups_ask_a_calibration_record_its_type():
    """Issue 23's rule: one place turns a record into what a stage needs (calibration/setups.py)."""
    found = [hit for name, path in _modules().items() if name != "epipolar.calibration.setups"
             for hit in _record_type_tests(path)]
    assert found == [], f"isinstance on a calibration record outside calibration/setups.py: {found}"
    # the check sees what it looks for
    setups = _modules()["epipolar.calibration.setups"]
    assert _record_type_tests(setups), "calibration/setups.py asks no record its type: the check looks for nothing"


def test_modules_stay_small():
    sizes = {p: len(p.read_text(encoding="utf-8").splitlines()) for p in list(SRC.rglob("*.py")) + list(
        (ROOT / "bench").glob("*.py"))}
    big = {str(p.relative_to(ROOT)): n for p, n in sizes.items() if n > 800}
    assert big == {}
    assert statistics.median(sizes.values()) < 300


def test_every_module_says_what_it_exports():
    missing, wrong = [], []
    for name, path in _modules().items():
        if path.name in ("__init__.py", "__main__.py") or ".cli" in name:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        defined = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
        for n in tree.body:
            if isinstance(n, ast.Assign):
                defined |= {t.id for t in n.targets if isinstance(t, ast.Name)}
            elif isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name):
                defined.add(n.target.id)
            elif isinstance(n, (ast.Import, ast.ImportFrom)):
                defined |= {(a.asname or a.name).split(".")[0] for a in n.names}
            elif isinstance(n, ast.Try):
                defined |= {t.id for s in n.body for t in getattr(s, "targets", []) if isinstance(t, ast.Name)}
        all_ = next((n for n in tree.body if isinstance(n, ast.Assign)
                     and any(isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets)), None)
        if all_ is None:
            missing.append(name)
            continue
        wrong += [f"{name}.{x}" for x in ast.literal_eval(all_.value) if x not in defined]
    assert missing == []
    assert wrong == []


def _run(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_import_epipolar_loads_no_heavy_module():
    """``import epipolar`` and the value types load neither SciPy's optimiser nor matplotlib nor aiohttp."""
    out = _run("""
        import sys
        import epipolar
        before = set(sys.modules)
        from epipolar import CameraModel, ImageSize, Pose, StereoRig, parse_board
        parse_board("chessboard:9x6:25mm")
        heavy = [m for m in ("scipy.optimize", "matplotlib", "aiohttp", "epipolar.calibration.mono",
                             "epipolar.detection.detect", "reportlab") if m in sys.modules]
        print(",".join(heavy))
    """)
    assert out.strip() == ""


def test_every_public_name_of_the_package_resolves():
    out = _run("""
        import epipolar, epipolar.apps, epipolar.calibration, epipolar.core, epipolar.depth, epipolar.detection
        import epipolar.io, epipolar.report, epipolar.sources, epipolar.stereo, epipolar.synth, epipolar.targets
        import epipolar.tracking
        bad = []
        for pkg in (epipolar, epipolar.apps, epipolar.calibration, epipolar.core, epipolar.depth, epipolar.detection,
                    epipolar.io, epipolar.report, epipolar.sources, epipolar.stereo, epipolar.synth, epipolar.targets,
                    epipolar.tracking):
            for name in pkg.__all__:
                try:
                    getattr(pkg, name)
                except Exception as exc:
                    bad.append(f"{pkg.__name__}.{name}: {exc!r}")
        print("\\n".join(bad))
    """)
    assert out.strip() == ""


def test_the_0_1_paths_still_work_with_a_deprecation_warning():
    import epipolar  # noqa: F401  (installs the finder)

    with pytest.warns(DeprecationWarning, match=r"epipolar\.camera\.CameraModel moved to epipolar\.core\.camera"):
        from epipolar.camera import CameraModel  # type: ignore[import-not-found]
    from epipolar.core.camera import CameraModel as New

    assert CameraModel is New
    with pytest.warns(DeprecationWarning, match=r"epipolar\.stereo\.calibrate_stereo moved to epipolar\.calibration"):
        from epipolar.stereo import calibrate_stereo  # type: ignore[attr-defined]
    from epipolar.calibration.stereo import calibrate_stereo as new_solver

    assert calibrate_stereo is new_solver
    with pytest.raises(ImportError):
        from epipolar.camera import NoSuchThing  # type: ignore[import-not-found]  # noqa: F401
