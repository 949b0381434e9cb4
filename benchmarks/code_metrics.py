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
                   r'|isinstance\([^)]*\b(Beam|Rod)\)', {"_tails.py", "_rod.py"}),
    "hydrodynamics": (r"head_modes is (not )?None|nonlocal_model is (not )?None"
                      r"|isinstance\([^)]*\b(Nonlocal|RFT)\)",
                      {"_hydrodynamics.py", "_nonlocal.py"}),
    "steady state": (r"uses_orbit\(|isinstance\([^)]*\b(PeriodicOrbit|Transient)\)"
                     r"|config\.orbit\b", {"_steady.py"}),
    "field": (r"isinstance\([^)]*\bSwitchingField\)", {"_fields.py"}),
}
# What a module may ask a strategy instead: its declared capabilities (not counted as branches).
CAPABILITIES = r"\.(continuable|fallback|repeats|local|exact_at_any_slope)\b"


def main(root):
    modules = sorted((pathlib.Path(root) / "robosperm_jax").glob("*.py"))
    texts = {m.name: m.read_text() for m in modules}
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
        counts = {k: len(re.findall(pattern, v)) for k, v in texts.items() if k not in own}
        print(f"branches on the {label} outside its modules:",
              {k: c for k, c in counts.items() if c}, "total", sum(counts.values()))
    counts = {k: len(re.findall(CAPABILITIES, v)) for k, v in texts.items()}
    print("capability queries (not branches on a type):",
          {k: c for k, c in counts.items() if c}, "total", sum(counts.values()))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else pathlib.Path(__file__).resolve().parent.parent)
