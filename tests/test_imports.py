"""The house reads one way: no import cycle, and no module imports one from
a later stage (part -> surface -> embed -> solid -> slice -> toolpaths ->
G-code -> printer; the check reads back embeddings and G-code; the pipeline
and the commands sit on top).  Read from the installed package's source."""

import ast
import importlib.util
from pathlib import Path

import pytest

# stage rank of every module (by longest matching prefix); a module may
# import only modules of its own rank or an earlier one
STAGES = [
    ("foundation", ["qr3d_slice", "qr3d_slice.errors", "qr3d_slice.jit", "qr3d_slice.atomic",
                    "qr3d_slice.parallel", "qr3d_slice.memo",
                    "qr3d_slice.jsonio", "qr3d_slice.qrcode", "qr3d_slice.profile",
                    "qr3d_slice.profiles"]),
    ("surface", ["qr3d_slice.bspline", "qr3d_slice.bspline_numba", "qr3d_slice.projection",
                 "qr3d_slice.projection_numba", "qr3d_slice.tessellate", "qr3d_slice.topology"]),
    ("part", ["qr3d_slice.model", "qr3d_slice.part_checks", "qr3d_slice.partfile",
              "qr3d_slice.brep"]),
    ("embed", ["qr3d_slice.embed"]),
    ("solid", ["qr3d_slice.solid", "qr3d_slice.export"]),
    ("slice", ["qr3d_slice.slicer"]),
    ("toolpaths", ["qr3d_slice.slicer.toolpaths", "qr3d_slice.slicer.paths",
                   "qr3d_slice.slicer.perimeters", "qr3d_slice.slicer.skin",
                   "qr3d_slice.slicer.infill", "qr3d_slice.slicer.raft"]),
    ("gcode", ["qr3d_slice.gcode", "qr3d_slice.gcode_estimate", "qr3d_slice.roads"]),
    ("check", ["qr3d_slice.check"]),
    ("printer", ["printer"]),
    ("pipeline", ["qr3d_slice.pipeline"]),
    ("batch", ["qr3d_slice.batch"]),
    ("face", ["qr3d_slice.commands", "qr3d_slice.cli", "qr3d_slice.__main__",
              "qr3d_slice.octoprint"]),
]
# shared by the slicing and the toolpath stages: the small types between them
SHARED = {"qr3d_slice.slicer.layer": "slice"}


def _rank(module: str) -> tuple[int, str]:
    if module in SHARED:
        name = SHARED[module]
        return next(i for i, (n, _) in enumerate(STAGES) if n == name), name
    best = None
    for i, (name, prefixes) in enumerate(STAGES):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > best[2]):
                best = (i, name, len(p))
    assert best is not None, f"{module} belongs to no stage: add it to STAGES"
    return best[0], best[1]


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in ("qr3d_slice", "printer"):
        root = Path(importlib.util.find_spec(pkg).origin).parent
        for f in root.rglob("*.py"):
            parts = list(f.relative_to(root.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def import_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports (anywhere in the file)."""
    mods = _modules()
    graph = {}
    for name, f in mods.items():
        pkg = name if f.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                    m = ".".join(base + ([node.module] if node.module else []))
                else:
                    m = node.module
                # `from pkg import mod` imports the submodule; `from mod import name`, mod
                subs = [f"{m}.{a.name}" for a in node.names if f"{m}.{a.name}" in mods]
                targets = subs if len(subs) == len(node.names) else [m] + subs
            else:
                continue
            deps |= {t for t in targets if t in mods and t != name}
        graph[name] = deps
    return graph


GRAPH = import_graph()


def test_every_module_has_a_stage():
    for m in GRAPH:
        _rank(m)


def test_no_import_cycle():
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m):
        state[m] = 1
        path.append(m)
        for d in sorted(GRAPH[m]):
            if state.get(d) == 1:
                cycle = path[path.index(d):] + [d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        path.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_only_earlier_stages(module):
    rank, stage = _rank(module)
    later = sorted(f"{d} ({_rank(d)[1]})" for d in GRAPH[module] if _rank(d)[0] > rank)
    assert not later, f"{module} ({stage}) imports a later stage: {', '.join(later)}"


def test_stage_packages_hold_no_command_line_code():
    for m, f in _modules().items():
        if _rank(m)[1] in ("face",):
            continue
        tree = ast.parse(f.read_text())
        imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert "argparse" not in imported, f"{m} parses a command line: that is the commands' job"
