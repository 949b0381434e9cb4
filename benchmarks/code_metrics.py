"""The package's shape, as issue-style figures: modules over 500 lines, functions over 80,
and how often code outside a strategy's module asks which strategy it has.

    python benchmarks/code_metrics.py [REPO_ROOT]
"""

import ast
import pathlib
import re
import sys

PATTERNS = {  # a branch on the strategy, as it was spelled before the strategies were objects
    "tail model": r'tail_model\s*[!=]=|\brod\s*=\s*config|if rod\b|not rod\b',
    "hydrodynamics": r"head_modes is (not )?None|nonlocal_model is (not )?None"
                     r"|isinstance\([^)]*Nonlocal\)",
    "steady state (uses_orbit)": r"uses_orbit\(",
}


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
    for label, pattern in PATTERNS.items():
        counts = {k: len(re.findall(pattern, v)) for k, v in texts.items()}
        print(f"{label}:", {k: c for k, c in counts.items() if c}, "total", sum(counts.values()))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else pathlib.Path(__file__).resolve().parent.parent)
