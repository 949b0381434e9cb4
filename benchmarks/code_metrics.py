"""The package's shape, as issue-style figures: modules over 500 lines, functions over 80,
and how often code outside a strategy's module asks which strategy it has.

    python benchmarks/code_metrics.py [REPO_ROOT]
"""

import ast
import pathlib
import re
import sys

# A branch on which strategy a run has, as it was spelled before the strategies were objects
# or as a type test: (pattern, the strategy family's own modules, where it is no branch).
PATTERNS = {
    "tail model": (r'tail_model\s*[!=]=|\brod\s*=\s*config|if rod\b|not rod\b'
                   r'|isinstance\([^)]*\b(Beam|Rod)\)', {"_tails"}),
    "hydrodynamics": (r"head_modes is (not )?None|nonlocal_model is (not )?None"
                      r"|isinstance\([^)]*\b(Nonlocal|RFT)\)",
                      {"_hydrodynamics"}),
    "steady state": (r"uses_orbit\(|isinstance\([^)]*\b(PeriodicOrbit|Transient)\)"
                     r"|config\.orbit\b", {"_steady"}),
    "field": (r"isinstance\([^)]*\bSwitchingField\)", {"_fields.py"}),
}
# What a module may ask a strategy instead: its declared capabilities (not counted as branches).
CAPABILITIES = r"\.(continuable|fallback|repeats|local|exact_at_any_slope)\b"


def main(root):
    package = pathlib.Path(root) / "robosperm_jax"
    modules = sorted(package.rglob("*.py"))
    texts = {str(m.relative_to(package)): m.read_text() for m in modules}
    print("modules over 500 lines:", {k: len(v.splitlines()) for k, v in texts.items()
                                       if len(v.splitlines()) > 500})
    long = []
    for name, text in texts.items():
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > 80:
                    long.append((f"{name}:{node.name}", lines))
    print("functions over 80 lines:", sorted(long, key=lambda x: -x[1]))
    for label, (pattern, own) in PATTERNS.items():
        counts = {k: len(re.findall(pattern, v)) for k, v in texts.items()
                  if k not in own and k.split("/")[0] not in own}
        print(f"branches on the {label} outside its modules:",
              {k: c for k, c in counts.items() if c}, "total", sum(counts.values()))
    private, graph = [], {}
    for name, text in texts.items():
        here = name[:-3].replace("/", ".").removesuffix(".__init__").removesuffix("__init__")
        graph[here] = set()
        for node in ast.parse(text).body:  # module-level imports: the import graph
            if not (isinstance(node, ast.ImportFrom) and node.level):
                continue
            base = here.split(".") if name.endswith("__init__.py") else here.split(".")[:-1]
            base = base[:len(base) - node.level + 1] if node.level > 1 else base
            target = ".".join([p for p in base if p] + ([node.module] if node.module else []))
            for alias in node.names:
                full = f"{target}.{alias.name}".strip(".")
                is_module = (package / (full.replace(".", "/") + ".py")).exists() or (
                    package / full.replace(".", "/")).is_dir()
                graph[here].add(full if is_module else target)
                if alias.name.startswith("_") and not is_module:
                    private.append(f"{name}: {target}.{alias.name}")
    print("underscore names imported from another module:", private or "none")
    print("import cycles:", _cycles(graph) or "none")
    counts = {k: len(re.findall(CAPABILITIES, v)) for k, v in texts.items()}
    print("capability queries (not branches on a type):",
          {k: c for k, c in counts.items() if c}, "total", sum(counts.values()))


def _cycles(graph):
    """The import cycles among the package's modules (each as a list of modules)."""
    found, state = [], {}

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if nxt not in graph:
                continue
            if state.get(nxt) == 1:
                found.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return found


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else pathlib.Path(__file__).resolve().parent.parent)
