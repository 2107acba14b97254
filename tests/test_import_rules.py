"""The package's import rules (ARCHITECTURE.md, docs/architecture.md), read from the source: every
`import cwi...` of every module, at module level or inside a function (a lazy import still ties
the two modules), except those under `if TYPE_CHECKING:` (types only, never run).

The known exceptions are listed below with the issue item that removes them; the lists must shrink,
not grow: a new violation or cycle fails, and so does an exception that no longer exists (so the
list is kept true)."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

FORBIDDEN: dict[str, set[str]] = {
  # robots is the ground floor.
  "robots": {
    "motion",
    "retarget",
    "datasets",
    "env",
    "learning",
    "tasks",
    "evaluation",
    "deploy",
    "variants",
    "baselines",
    "runs",
    "scripts",
  },
  # motion / retarget / datasets know nothing of env or training.
  "motion": {"retarget", "datasets", "env", "learning", "tasks", "evaluation", "baselines", "runs"},
  "retarget": {"datasets", "env", "learning", "tasks", "evaluation", "baselines", "runs"},
  "datasets": {"env", "learning", "tasks", "evaluation", "baselines", "runs"},
  # env (the MDP's terms) imports no learning, task, evaluation, variants or baselines.
  "env": {"learning", "tasks", "evaluation", "variants", "baselines", "deploy", "runs", "scripts"},
  # The learner knows the env's reward groups and windows, not the tasks built from them, and
  # opens checkpoint files through `cwi.checkpoints`, not through a run.
  "learning": {"tasks", "evaluation", "variants", "baselines", "deploy", "runs", "scripts"},
  # The task layer (as mjlab's tasks/) sits on env, learning, robots and datasets; the methods
  # (variants, baselines), runs and the scripts sit above it.
  "tasks": {"evaluation", "variants", "baselines", "deploy", "runs", "scripts"},
  "checkpoints": {
    "robots",
    "motion",
    "retarget",
    "datasets",
    "env",
    "learning",
    "tasks",
    "runs",
  },
  "geometry": {"robots", "motion", "retarget", "datasets", "env", "learning", "deploy"},
}
"""Package -> the packages it must not import."""

KNOWN_VIOLATIONS: set[tuple[str, str]] = set()
KNOWN_CYCLES: set[frozenset[str]] = set()

DEPLOY_WITHOUT_TRAINING = ("observation", "sim2sim", "scene", "sources", "video", "policy_file")
"""deploy modules that a robot's computer runs: no training code, torch or mjlab."""


def _module_name(path: Path) -> str:
  parts = list(path.relative_to(SRC).with_suffix("").parts)
  return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_lines(tree: ast.AST) -> set[int]:
  lines: set[int] = set()
  for node in ast.walk(tree):
    if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
      for child in node.body:
        lines.update(range(child.lineno, (child.end_lineno or child.lineno) + 1))
  return lines


def import_graph() -> dict[str, set[str]]:
  """module -> the cwi modules (or packages) it imports, TYPE_CHECKING imports left out."""
  modules = {_module_name(p): p for p in (SRC / "cwi").rglob("*.py")}
  graph: dict[str, set[str]] = defaultdict(set)
  for name, path in modules.items():
    tree = ast.parse(path.read_text())
    skip = _type_checking_lines(tree)
    for node in ast.walk(tree):
      if getattr(node, "lineno", None) in skip:
        continue
      targets: list[str] = []
      if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
      elif isinstance(node, ast.Import):
        targets = [a.name for a in node.names]
      for target in targets:
        if target in modules and target != name:
          graph[name].add(target)
    graph.setdefault(name, set())
  return graph


def _package(module: str) -> str:
  parts = module.split(".")
  return parts[1] if len(parts) > 1 else ""


def _cycles(graph: dict[str, set[str]]) -> set[frozenset[str]]:
  """The strongly connected components of more than one module (Tarjan)."""
  index: dict[str, int] = {}
  low: dict[str, int] = {}
  stack: list[str] = []
  on_stack: set[str] = set()
  found: set[frozenset[str]] = set()

  def visit(v: str) -> None:
    index[v] = low[v] = len(index)
    stack.append(v)
    on_stack.add(v)
    for w in graph[v]:
      if w not in index:
        visit(w)
        low[v] = min(low[v], low[w])
      elif w in on_stack:
        low[v] = min(low[v], index[w])
    if low[v] == index[v]:
      component = set()
      while True:
        w = stack.pop()
        on_stack.discard(w)
        component.add(w)
        if w == v:
          break
      if len(component) > 1:
        found.add(frozenset(component))

  for v in sorted(graph):
    if v not in index:
      visit(v)
  return found


def test_layers_import_only_downwards() -> None:
  graph = import_graph()
  violations = {
    (m, t)
    for m, targets in graph.items()
    for t in targets
    if _package(t) in FORBIDDEN.get(_package(m), set())
  }
  assert violations - KNOWN_VIOLATIONS == set(), "new import-rule violations"
  assert KNOWN_VIOLATIONS - violations == set(), "fixed: remove them from KNOWN_VIOLATIONS"


def test_no_new_import_cycles() -> None:
  cycles = _cycles(import_graph())
  assert cycles - KNOWN_CYCLES == set(), "new import cycles"
  assert KNOWN_CYCLES - cycles == set(), "fixed: remove them from KNOWN_CYCLES"


def test_deploy_runtime_imports_no_training_code() -> None:
  graph = import_graph()
  # examples: where the shipped data lies (the default policy of sim2sim / teleop); stdlib only.
  allowed = {"deploy", "examples", "files", "geometry"}
  for name in DEPLOY_WITHOUT_TRAINING:
    module = f"cwi.deploy.{name}"
    assert {_package(t) for t in graph[module]} <= allowed, (module, graph[module])
