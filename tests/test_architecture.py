"""Architecture rules of lrbo_lib, checked on the source (ast), without importing it.

Each rule is a function over {module name: source text}; the tests run them on the real
package and, to show that every rule can fail, on small crafted packages.

Rules:
(a) no import cycle between lrbo_lib modules (module- and function-level imports are
    both edges; relative imports are resolved; ``from .detection import X`` is an edge
    to ``lrbo_lib.detection``, or to ``lrbo_lib.detection.X`` when X is a submodule);
(b) no import of an underscore-named (private) symbol or module from another module;
(c) detection never imports registration, and registration never imports detection;
(d) the pipeline modules never import the simulator (``lrbo_lib.sim``) or the trainers
    (``lrbo_lib.train``);
(e) no module over 500 lines;
(f) ``calibrate_capture`` at most 80 lines;
(g) no ``print(`` outside the command line (``lrbo_lib/cli.py``, or the ``lrbo_lib.cli``
    package once it is one);
(h) no ``torch.load`` without ``weights_only=True``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "lrbo_lib"
MAX_MODULE_LINES = 500
MAX_CALIBRATE_CAPTURE_LINES = 80
#: (c): layers that must not import each other
SEPARATE = (("lrbo_lib.detection", "lrbo_lib.registration"),)
#: (d): the pipeline, and what it must not import
PIPELINE = ("lrbo_lib.detection", "lrbo_lib.registration", "lrbo_lib.calibration",
            "lrbo_lib.quality", "lrbo_lib.config", "lrbo_lib.pointcloud", "lrbo_lib.transforms",
            "lrbo_lib.models")
FORBIDDEN_FOR_PIPELINE = ("lrbo_lib.sim", "lrbo_lib.train")
PRINT_ALLOWED = ("lrbo_lib.cli",)


# --------------------------------------------------------------------------- reading
def read_package(root: Path, name: str = "lrbo_lib") -> dict:
    """{dotted module name: (path, source)} of every .py file under ``root``."""
    mods = {}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).with_suffix("")
        parts = [name, *rel.parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = (path, path.read_text())
    return mods


def _is_package(mods, name):
    path = mods[name][0]
    return path.name == "__init__.py"


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def imports(mods: dict, module: str):
    """[(imported module, imported names or None, lineno)] of ``module``, every import
    statement anywhere in the file, relative ones resolved."""
    path, src = mods[module]
    tree = ast.parse(src, filename=str(path))
    here = module if _is_package(mods, module) else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                out.append((a.name, None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((target, [a.name for a in node.names], node.lineno))
    return out


def import_edges(mods: dict) -> dict:
    """{module: {lrbo_lib module it imports: first line}} over the package."""
    edges = {}
    for m in mods:
        e = {}
        for target, names, line in imports(mods, m):
            hits = []
            if names:  # `from pkg import sub` imports the submodule pkg.sub
                hits = [f"{target}.{n}" for n in names if f"{target}.{n}" in mods]
            if not hits or len(hits) < len(names or []):
                # the target itself (or its nearest enclosing module in the package)
                t = target
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t:
                    hits.append(t)
            for h in hits:
                if h != m:
                    e.setdefault(h, line)
        edges[m] = e
    return edges


# ----------------------------------------------------------------------------- rules
def find_cycles(mods: dict) -> list:
    """Strongly connected components (Tarjan) with more than one module, each sorted."""
    edges = import_edges(mods)
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def _file(mods, module):
    return module.replace(".", "/") + ("/__init__.py" if _is_package(mods, module) else ".py")


def _cycle_report(mods, comp):
    edges = import_edges(mods)
    lines = [f"{a} -> {b} ({_file(mods, a)}:{edges[a][b]})"
             for a in comp for b in comp if b in edges[a]]
    return "import cycle: " + "; ".join(lines)


def private_imports(mods: dict) -> list:
    """'module:line imports X' for every underscore-named symbol or module imported."""
    bad = []
    for m in mods:
        for target, names, line in imports(mods, m):
            if target == "__future__":
                continue
            parts = target.split(".")
            if any(p.startswith("_") and not (p.startswith("__") and p.endswith("__"))
                   for p in parts):
                bad.append(f"{m}:{line} imports private module {target}")
            for n in names or ():
                if n.startswith("_") and not (n.startswith("__") and n.endswith("__")):
                    bad.append(f"{m}:{line} imports private name {n} from {target}")
    return bad


def layer_violations(mods: dict, sources, forbidden) -> list:
    """'module:line -> target' for every module under ``sources`` importing under
    ``forbidden`` (prefixes)."""
    bad = []
    edges = import_edges(mods)
    for m, e in edges.items():
        if not any(_within(m, s) for s in sources):
            continue
        for t, line in e.items():
            if any(_within(t, f) for f in forbidden):
                bad.append(f"{m}:{line} -> {t}")
    return bad


def long_modules(mods: dict, limit=MAX_MODULE_LINES) -> list:
    return [f"{m}: {len(src.splitlines())} lines" for m, (_, src) in mods.items()
            if len(src.splitlines()) > limit]


def function_length(mods: dict, module: str, func: str) -> int:
    tree = ast.parse(mods[module][1])
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name == func:
            return node.end_lineno - node.lineno + 1
    raise LookupError(f"{module} has no function {func}")


def print_calls(mods: dict, allowed=PRINT_ALLOWED) -> list:
    bad = []
    for m, (path, src) in mods.items():
        if any(_within(m, a) for a in allowed):
            continue
        for node in ast.walk(ast.parse(src)):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id == "print"):
                bad.append(f"{m}:{node.lineno}")
    return bad


def _dotted(node) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return ""


def unsafe_torch_loads(mods: dict) -> list:
    """torch.load calls (also through a name bound by ``from torch import load``) without
    ``weights_only=True``."""
    bad = []
    for m, (_, src) in mods.items():
        tree = ast.parse(src)
        aliases = {a.asname or a.name for node in ast.walk(tree)
                   if isinstance(node, ast.ImportFrom) and node.module == "torch"
                   for a in node.names if a.name == "load"}
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            name = _dotted(node.func)
            if not (name == "torch.load" or name.endswith(".torch.load") or name in aliases):
                continue
            safe = any(k.arg == "weights_only" and isinstance(k.value, ast.Constant)
                       and k.value.value is True for k in node.keywords)
            if not safe:
                bad.append(f"{m}:{node.lineno}")
    return bad


# ------------------------------------------------------------- the real package
@pytest.fixture(scope="module")
def mods():
    m = read_package(PKG)
    assert "lrbo_lib.calibration" in m and "lrbo_lib.detection" in m
    return m


def test_no_import_cycles(mods):
    cycles = find_cycles(mods)
    assert not cycles, "\n".join(_cycle_report(mods, c) for c in cycles)


def test_no_private_imports(mods):
    bad = private_imports(mods)
    assert not bad, "\n".join(bad)


def test_detection_and_registration_are_independent(mods):
    bad = []
    for a, b in SEPARATE:
        bad += layer_violations(mods, [a], [b]) + layer_violations(mods, [b], [a])
    assert not bad, "\n".join(bad)


def test_pipeline_never_imports_the_simulator_or_the_trainers(mods):
    bad = layer_violations(mods, PIPELINE, FORBIDDEN_FOR_PIPELINE)
    assert not bad, "\n".join(bad)


def test_modules_are_at_most_500_lines(mods):
    bad = long_modules(mods)
    assert not bad, "\n".join(bad)


def test_calibrate_capture_is_short(mods):
    n = function_length(mods, "lrbo_lib.calibration", "calibrate_capture")
    assert n <= MAX_CALIBRATE_CAPTURE_LINES, f"calibrate_capture is {n} lines"


def test_only_the_cli_prints(mods):
    bad = print_calls(mods)
    assert not bad, "print( outside lrbo_lib.cli: " + ", ".join(bad)


def test_no_unsafe_torch_load(mods):
    bad = unsafe_torch_loads(mods)
    assert not bad, "torch.load without weights_only=True: " + ", ".join(bad)


# ------------------------------------------------- the rules catch what they should
def _fake(tmp_path, files: dict) -> dict:
    for rel, text in files.items():
        p = tmp_path / "lrbo_lib" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return read_package(tmp_path / "lrbo_lib")


def test_rules_catch_crafted_violations(tmp_path):
    mods = _fake(tmp_path, {
        "__init__.py": "from .detection import detect\n",
        "detection/__init__.py": "from .geometric import detect\n",
        "detection/geometric.py": ("from ..pointcloud import voxel\n"
                                   "def detect():\n    from ..registration.icp import refine\n"
                                   "    print('x')\n"),
        "registration/__init__.py": "",
        "registration/icp.py": ("import torch\nfrom ..sim.cell import _helper\n"
                                "def refine():\n    return torch.load('w.pt')\n"),
        "sim/__init__.py": "",
        "sim/cell.py": "from lrbo_lib.registration import icp\n_helper = 1\n",
        "pointcloud.py": "from . import _private\nfrom ._private import y\n" + "x = 1\n" * 501,
        "_private.py": "y = 1\n",
        "calibration.py": "def calibrate_capture():\n" + "    x = 1\n" * 80,
        "cli/__init__.py": "print('fine here')\n",
        "cli/training.py": "print('and here')\n",
        "clinic.py": "print('not here')\n",
        "models/__init__.py": ("import torch\nfrom torch import load as tl\n"
                               "a = torch.load('a', weights_only=True)\n"
                               "b = tl('b')\nc = torch.load('c', weights_only=False)\n"),
    })
    # (a) a function-level import closes registration.icp -> sim.cell -> registration.icp
    cycles = find_cycles(mods)
    assert ["lrbo_lib.registration.icp", "lrbo_lib.sim.cell"] in cycles
    # `from .. import __version__` (in a function) of a module the root imports is a cycle
    # through the root __init__
    mods2 = _fake(tmp_path / "v", {"__init__.py": "from .sim import run\n__version__ = '1'\n",
                                   "sim.py": "def run():\n    from . import __version__\n"})
    assert find_cycles(mods2) == [["lrbo_lib", "lrbo_lib.sim"]]
    # `from lrbo_lib.registration import icp` is an edge to the submodule
    assert "lrbo_lib.registration.icp" in import_edges(mods)["lrbo_lib.sim.cell"]
    # `from .detection import detect` is an edge to the package __init__
    assert "lrbo_lib.detection" in import_edges(mods)["lrbo_lib"]
    # (b)
    priv = "\n".join(private_imports(mods))
    assert "private name _helper" in priv and "private module lrbo_lib._private" in priv
    assert "private name _private" in priv
    # (c), function level
    assert layer_violations(mods, ["lrbo_lib.detection"], ["lrbo_lib.registration"]) == [
        "lrbo_lib.detection.geometric:3 -> lrbo_lib.registration.icp"]
    # (d)
    assert layer_violations(mods, PIPELINE, FORBIDDEN_FOR_PIPELINE) == [
        "lrbo_lib.registration.icp:2 -> lrbo_lib.sim.cell"]
    # (e)
    assert long_modules(mods) == ["lrbo_lib.pointcloud: 503 lines"]
    # (f)
    assert function_length(mods, "lrbo_lib.calibration", "calibrate_capture") == 81
    # (g)
    assert print_calls(mods) == ["lrbo_lib.clinic:1", "lrbo_lib.detection.geometric:4"]
    # (h)
    assert unsafe_torch_loads(mods) == ["lrbo_lib.models:4", "lrbo_lib.models:5",
                                        "lrbo_lib.registration.icp:4"]


def test_rules_pass_a_clean_package(tmp_path):
    mods = _fake(tmp_path, {
        "__init__.py": "from .detection import detect\nfrom . import calibration\n",
        "detection/__init__.py": "from .geometric import detect\n",
        "detection/geometric.py": "from ..pointcloud import voxel\ndef detect():\n    pass\n",
        "pointcloud.py": "from __future__ import annotations\ndef voxel():\n    pass\n",
        "calibration.py": ("from .detection import detect\n"
                           "def calibrate_capture():\n    return detect()\n"),
        "cli.py": "def main():\n    from . import __version__\n    print(__version__)\n",
    })
    assert find_cycles(mods) == [] and private_imports(mods) == []
    assert layer_violations(mods, PIPELINE, FORBIDDEN_FOR_PIPELINE) == []
    assert long_modules(mods) == [] and print_calls(mods) == []
    assert unsafe_torch_loads(mods) == []
