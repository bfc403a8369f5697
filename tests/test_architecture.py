"""The package layout is the architecture: this module checks it from the import graph.

The graph is read statically: every module of ``csa_cli`` is parsed with :mod:`ast`
and each ``import`` / ``from ... import`` becomes an edge, relative imports resolved
against the importing module. Imports inside functions count too (they form cycles
at run time just the same); imports under ``if TYPE_CHECKING:`` do not (they never
run). Imports by computed name (``importlib.import_module(name)``, as in the lazy
exports of ``csa_cli.devices``) are not seen. An import of ``csa_cli.a.b`` is an edge
to the longest prefix of that name that is a module or package: ``from csa_cli.a
import b`` to ``csa_cli.a.b`` when ``b`` is a module, else to ``csa_cli.a``.

The rules (STYLE.md, issue 21):

- no cycle between modules;
- a file format (``csa_cli.files``) never imports a command module;
- running (the run loop, conditions, operators, simulator, devices) never imports
  reporting (``csa_cli.report``);
- ``csa_cli.core`` imports only the standard library, numpy, scipy and itself;
- only ``csa_cli.sim`` imports pybullet;
- no module is over 500 lines unless its docstring has a line starting with
  "Why this module is long:".

``PENDING`` lists today's violations in files this change does not own (issue 21),
each with what it needs; an entry that no longer holds makes its test fail until it is
removed from the list, so the list only shrinks.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import csa_cli

PACKAGE_DIR = Path(csa_cli.__file__).resolve().parent
ROOT = "csa_cli"
MAX_LINES = 500
LONG_REASON = "Why this module is long:"

# Command modules: what the click CLI calls. A file format must not depend on any.
COMMAND_MODULES = frozenset(
    {
        "csa_cli.cli",
        "csa_cli.learn",
        "csa_cli.run",
        "csa_cli.fit",
        "csa_cli.plots",
        "csa_cli.surface_cmd",
        "csa_cli.report.cli",
        "csa_cli.report.build",
        "csa_cli.devices.cli",
    }
)

# Running: everything a run executes. None of it may import csa_cli.report.
RUNNING_PREFIXES = (
    "csa_cli.run",
    "csa_cli.loop",
    "csa_cli.conditions",
    "csa_cli.operators",
    "csa_cli.sim",
    "csa_cli.devices",
)
RUNNING_EXCEPT = frozenset({"csa_cli.devices.cli"})

CORE_ALLOWED_THIRD_PARTY = frozenset({"numpy", "scipy"})
#: Top-level names of the pybullet distribution: only csa_cli.sim may import them.
PYBULLET = frozenset({"pybullet", "pybullet_data", "pybullet_utils", "pybullet_envs"})

# Violations known and left for later, each as (rule, key) as the tests below report
# it; an entry that no longer holds fails its test too, so the list can only shrink.
# None today: every rule is 0.
PENDING: frozenset[tuple[str, str]] = frozenset()


@dataclass(frozen=True)
class Edge:
    """One import statement: ``source`` imports ``target`` at ``line``."""

    source: str
    target: str
    line: int


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE_DIR.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _all_modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


MODULES = _all_modules()


def _is_type_checking(test: ast.expr) -> bool:
    if isinstance(test, ast.Name):
        return test.id == "TYPE_CHECKING"
    if isinstance(test, ast.Attribute):
        return test.attr == "TYPE_CHECKING"
    return False


def _import_nodes(tree: ast.AST):
    """Yield every Import / ImportFrom node, skipping ``if TYPE_CHECKING:`` bodies."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _resolve_relative(module: str, is_package: bool, level: int, name: str | None) -> str:
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def _internal_target(name: str) -> str:
    """The longest prefix of dotted ``name`` that is a csa_cli module or package."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    raise AssertionError(f"import of unknown csa_cli module {name!r}")


def imports_of(module: str) -> tuple[list[Edge], list[Edge]]:
    """Internal and external import edges of one module.

    Returns
    -------
    internal : list of Edge
        Targets are csa_cli module names.
    external : list of Edge
        Targets are top-level distribution names (``numpy``, ``os``, ...).
    """
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    internal: list[Edge] = []
    external: list[Edge] = []
    for node in _import_nodes(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif node.level:
            pkg = _resolve_relative(module, is_package, node.level, node.module)
            names = [f"{pkg}.{alias.name}" for alias in node.names]
        else:
            names = [f"{node.module}.{alias.name}" for alias in node.names]
        for name in names:
            top = name.split(".")[0]
            if top == ROOT:
                target = _internal_target(name)
                if target != module:
                    internal.append(Edge(module, target, node.lineno))
            else:
                external.append(Edge(module, top, node.lineno))
    return internal, external


def _graph() -> tuple[dict[str, list[Edge]], dict[str, list[Edge]]]:
    internal, external = {}, {}
    for module in MODULES:
        internal[module], external[module] = imports_of(module)
    return internal, external


GRAPH, EXTERNAL = _graph()


def _in(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def find_cycles(graph: dict[str, list[Edge]]) -> list[list[str]]:
    """Every strongly connected component of more than one module, as one cycle each.

    Each cycle is returned as a chain ``[a, b, ..., a]`` through the component found
    by a breadth-first search from its smallest member back to itself.
    """
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    counter = 0

    def strongconnect(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for edge in graph[v]:
            w = edge.target
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph)))
    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return [_cycle_through(graph, comp) for comp in sorted(components)]


def _cycle_through(graph: dict[str, list[Edge]], component: list[str]) -> list[str]:
    members = set(component)
    start = component[0]
    parent: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for edge in sorted(graph[v], key=lambda e: e.target):
                w = edge.target
                if w not in members:
                    continue
                if w == start:
                    chain = [v]
                    while chain[-1] != start:
                        chain.append(parent[chain[-1]])
                    return [start, *reversed(chain[:-1]), start] if v != start else [start]
                if w not in parent:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {component}")


def _check(found: dict[str, list[str]], rule: str) -> None:
    """Fail on violations of ``rule`` not in PENDING and on PENDING entries that hold
    no more. ``found``: key (as in PENDING) -> where it happens."""
    pending = {key for r, key in PENDING if r == rule}
    new = sorted(set(found) - pending)
    fixed = sorted(pending - set(found))
    lines = []
    if new:
        lines.append(f"{rule}: {len(new)} violation(s):")
        lines += [f"  {key}  ({', '.join(found[key])})" if found[key] else f"  {key}"
                  for key in new]  # fmt: skip
    if fixed:
        lines.append(f"{rule}: PENDING entries that no longer hold (remove them):")
        lines += [f"  {key}" for key in fixed]
    assert not lines, "\n".join(lines)


def _edges_found(edges) -> dict[str, list[str]]:
    """Violating edges keyed ``"a imports b"`` (line numbers change with every edit),
    each with the lines where it happens."""
    found: dict[str, list[str]] = {}
    for e in sorted(edges, key=lambda e: (e.source, e.target, e.line)):
        found.setdefault(f"{e.source} imports {e.target}", []).append(f"line {e.line}")
    return found


# ---------------------------------------------------------------- the graph itself


def test_graph_reader_sees_relative_function_level_and_skips_type_checking(tmp_path):
    src = (
        "from typing import TYPE_CHECKING\n"
        "from . import atomic\n"
        "from ..core import frames\n"
        "if TYPE_CHECKING:\n"
        "    from csa_cli import run\n"
        "def f():\n"
        "    import csa_cli.logs.logger\n"
        "    from csa_cli.errors import CsaError\n"
    )
    nodes = list(_import_nodes(ast.parse(src)))
    assert len(nodes) == 5
    assert _resolve_relative("csa_cli.files.x", False, 1, None) == "csa_cli.files"
    assert _resolve_relative("csa_cli.files.x", False, 2, "core") == "csa_cli.core"
    assert _resolve_relative("csa_cli.files", True, 1, "atomic") == "csa_cli.files.atomic"
    assert _internal_target("csa_cli.errors.CsaError") == "csa_cli.errors"
    assert _internal_target("csa_cli.core.frames") == "csa_cli.core.frames"


def test_cycle_finder_reports_a_readable_chain():
    g = {
        "a": [Edge("a", "b", 1)],
        "b": [Edge("b", "c", 1)],
        "c": [Edge("c", "a", 1), Edge("c", "d", 1)],
        "d": [],
    }
    assert find_cycles(g) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": [Edge("a", "b", 1)], "b": []}) == []


def test_every_module_is_in_the_graph():
    assert "csa_cli.core.surface" in GRAPH
    assert "csa_cli.files.demo_file" in GRAPH
    assert any(e.target == "csa_cli.errors" for e in GRAPH["csa_cli.files.task_file"])


# ---------------------------------------------------------------- the rules


def test_no_import_cycles():
    _check({" -> ".join(c): [] for c in find_cycles(GRAPH)}, "cycle")


def test_file_formats_never_import_commands():
    edges = [
        e
        for m, out in GRAPH.items()
        if _in(m, "csa_cli.files")
        for e in out
        if e.target in COMMAND_MODULES
    ]
    _check(_edges_found(edges), "files->command")


def _is_running(module: str) -> bool:
    return module not in RUNNING_EXCEPT and any(_in(module, p) for p in RUNNING_PREFIXES)


def test_running_never_imports_reporting():
    edges = [
        e
        for m, out in GRAPH.items()
        if _is_running(m)
        for e in out
        if _in(e.target, "csa_cli.report")
    ]
    _check(_edges_found(edges), "running->report")


def test_core_imports_only_stdlib_numpy_scipy_and_core():
    allowed = set(sys.stdlib_module_names) | CORE_ALLOWED_THIRD_PARTY | {"__future__"}
    core = [m for m in GRAPH if _in(m, "csa_cli.core")]
    edges = [e for m in core for e in GRAPH[m] if not _in(e.target, "csa_cli.core")]
    edges += [e for m in core for e in EXTERNAL[m] if e.target not in allowed]
    _check(_edges_found(edges), "core")


def test_only_sim_imports_pybullet():
    edges = [
        e
        for m, out in EXTERNAL.items()
        if not _in(m, "csa_cli.sim")
        for e in out
        if e.target in PYBULLET
    ]
    _check(_edges_found(edges), "pybullet")


def test_long_modules_say_why():
    found = {}
    for module, path in MODULES.items():
        text = path.read_text(encoding="utf-8")
        n = len(text.splitlines())
        doc = ast.get_docstring(ast.parse(text)) or ""
        if n > MAX_LINES and not any(ln.strip().startswith(LONG_REASON) for ln in doc.splitlines()):
            found[module] = [f"{n} lines, no '{LONG_REASON}' line in its docstring"]
    _check(found, "long")


# ---------------------------------------------------------------- the same at run time

BLOCKED = ["pybullet", "trimesh", "rerun", "mcap", "yaml", "click", "matplotlib", "pybullet_data"]

PURITY_SCRIPT = """
import importlib, sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ImportError("blocked for the purity test: " + name)
        return None
sys.meta_path.insert(0, Block())
for mod in {mods!r}:
    importlib.import_module(mod)
print("ok", len({mods!r}))
"""


def test_core_imports_with_heavy_dependencies_blocked():
    """The static rule above, confirmed by importing every core module for real."""
    mods = sorted(m for m in MODULES if _in(m, "csa_cli.core"))
    assert "csa_cli.core.surface" in mods
    code = PURITY_SCRIPT.format(blocked=BLOCKED, mods=mods)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("ok")


def test_cli_help_does_not_import_heavy_modules():
    code = (
        "import sys; from csa_cli import cli; "
        "heavy = [m for m in ('pybullet', 'trimesh', 'rerun', 'mcap', 'matplotlib', 'scipy') "
        "if m in sys.modules]; print(heavy)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


#: What ``csa run`` imports in its own process before its loop (the command, the loop,
#: the cell, the trace reader, the logger's front end).
RUN_MODULES = ("csa_cli.cli", "csa_cli.run", "csa_cli.loop.loop", "csa_cli.sim.robot_cell",
               "csa_cli.accel.tick", "csa_cli.logs.logger", "csa_cli.logs.worker",
               "csa_cli.devices.trace")  # fmt: skip
#: Not imported by those: the log writers (their own process; imported where an inline
#: writer is made), reporting, the study engine, the TLX server, and trimesh (where a
#: mesh file is read).
NOT_FOR_A_RUN = ("matplotlib", "rerun", "mcap", "mcap_ros2", "pyarrow", "ray", "trimesh",
                 "csa_cli.logs.rrd", "csa_cli.logs.mcap_write", "csa_cli.logs.ros2",
                 "csa_cli.report.build", "csa_cli.report.figures", "csa_cli.study.engine",
                 "csa_cli.tlx.server")  # fmt: skip


def test_a_run_imports_no_log_writer_reporting_or_study():
    code = (
        f"import importlib, sys; [importlib.import_module(m) for m in {RUN_MODULES!r}]; "
        f"print([m for m in {NOT_FOR_A_RUN!r} if m in sys.modules])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


# ---------------------------------------------------------------- data, not names

#: The bundled tasks' names and the prefixes of their segments' names: code must never
#: branch on them (a task's variability, measures and operator are data).
BUNDLED_TASKS = tuple(sorted(p.stem for p in (PACKAGE_DIR.parent / "tasks").glob("*.yaml")))
SEGMENT_PREFIXES = ("approach_", "transfer_", "insert_", "retreat_", "roll_", "lift_",
                    "circle_", "pick_", "to_holder_", "touch_", "to_datum_")  # fmt: skip
#: Name branches left to remove (none: the baseline experts' speeds come from a motor
#: model, docs/decisions/0013).
NAME_PENDING: frozenset = frozenset()


def _name_branches(tree: ast.AST, module: str) -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}

    def note(node, func: str, what: str) -> None:
        found.setdefault(f"{module}:{func}", []).append(f"line {node.lineno}: {what}")

    for func in ast.walk(tree):
        if not isinstance(func, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for node in ast.walk(func):
            if isinstance(node, ast.Compare):
                for side in (node.left, *node.comparators):
                    if isinstance(side, ast.Constant) and side.value in BUNDLED_TASKS:
                        note(node, func.name, f"compares with the task name {side.value!r}")
                    if (isinstance(side, ast.Attribute) and side.attr == "name"
                            and isinstance(side.value, ast.Attribute | ast.Name)
                            and getattr(side.value, "attr", getattr(side.value, "id", ""))
                            == "task"):  # fmt: skip
                        note(node, func.name, "compares the task's name")
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("startswith", "endswith")):  # fmt: skip
                for arg in node.args:
                    vals = arg.elts if isinstance(arg, ast.Tuple) else [arg]
                    for v in vals:
                        if isinstance(v, ast.Constant) and v.value in SEGMENT_PREFIXES:
                            note(node, func.name, f"matches segment names {v.value!r}")
    return found


def test_no_code_branches_on_a_task_or_segment_name():
    assert {"rivets", "polishing", "layup"} <= set(BUNDLED_TASKS)
    found: dict[str, list[str]] = {}
    for module, path in MODULES.items():
        found.update(_name_branches(ast.parse(path.read_text(encoding="utf-8")), module))
    new = sorted(set(found) - NAME_PENDING)
    fixed = sorted(NAME_PENDING - set(found))
    assert not new, "\n".join(f"{k}: {'; '.join(found[k])}" for k in new)
    assert not fixed, f"NAME_PENDING entries that no longer hold: {fixed}"


def test_the_name_branch_finder_sees_branches():
    src = (
        "def f(task, seg):\n"
        "    if task.name == 'x':\n"
        "        pass\n"
        "    if seg.startswith('insert_'):\n"
        "        pass\n"
        "    return 'rivets' == seg\n"
    )
    found = _name_branches(ast.parse(src), "m")
    assert len(found["m:f"]) == 3, found
