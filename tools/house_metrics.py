"""The four figures of the package's architecture (issue 19), measured with ``ast``.

* the share of ``semvol_cli/``'s lines held by its largest first-level subpackage;
* the longest function body (lines), outside the CLI and inside it (command bodies);
* imports of the package's own modules made inside functions outside ``cli/``.

Prints them with the limits; ``--check`` exits 1 when a figure is over its limit.

Run: ``python tools/house_metrics.py [--check] [--top 5]``
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "semvol_cli"
LIMITS = {"largest_subpackage_share": 0.18, "longest_function": 80, "longest_cli_command": 30, "inner_imports": 10}


def _body_lines(node: ast.AST) -> int:
    body = node.body  # type: ignore[attr-defined]
    first = body[0]
    if isinstance(first, ast.Expr) and isinstance(getattr(first, "value", None), ast.Constant) and len(body) > 1:
        first = body[1]  # the docstring does not count
    return node.end_lineno - first.lineno + 1  # type: ignore[attr-defined]


def measure() -> dict:
    lines: Counter[str] = Counter()
    funcs, commands, inner = [], [], []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        text = path.read_text(encoding="utf-8")
        n = len(text.splitlines())
        lines[rel.parts[0] if len(rel.parts) > 1 else "(top)"] += n
        tree = ast.parse(text)
        in_cli = rel.parts[0] == "cli"
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                (commands if in_cli else funcs).append((_body_lines(node), f"{rel}:{node.name}"))
                if not in_cli:
                    for sub in ast.walk(node):
                        if isinstance(sub, ast.ImportFrom) and (sub.module or "").startswith("semvol_cli"):
                            inner.append(f"{rel}:{node.name} <- {sub.module}")
    total = sum(lines.values())
    pkg, pkg_lines = max(((k, v) for k, v in lines.items() if k != "(top)"), key=lambda kv: kv[1])
    return {"total_lines": total, "subpackages": dict(lines.most_common()),
            "largest_subpackage": pkg, "largest_subpackage_share": pkg_lines / total,
            "functions": sorted(funcs, reverse=True), "commands": sorted(commands, reverse=True),
            "longest_function": max(funcs)[0], "longest_cli_command": max(commands)[0],
            "inner_imports": len(inner), "inner_import_sites": inner}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--top", type=int, default=5)
    args = ap.parse_args()
    m = measure()
    print(f"semvol_cli: {m['total_lines']} lines; by subpackage: " +
          ", ".join(f"{k} {v}" for k, v in m["subpackages"].items()))
    rows = [("largest_subpackage_share", f"{100 * m['largest_subpackage_share']:.1f} % ({m['largest_subpackage']})",
             f"<= {100 * LIMITS['largest_subpackage_share']:.0f} %"),
            ("longest_function", f"{m['longest_function']} lines ({m['functions'][0][1]})",
             f"<= {LIMITS['longest_function']}"),
            ("longest_cli_command", f"{m['longest_cli_command']} lines ({m['commands'][0][1]})",
             f"<= {LIMITS['longest_cli_command']}"),
            ("inner_imports", f"{m['inner_imports']}", f"<= {LIMITS['inner_imports']}")]
    over = []
    for key, value, limit in rows:
        bad = m[key] > LIMITS[key]
        over += [key] if bad else []
        print(f"{key:26s} {value:60s} limit {limit}{'   OVER' if bad else ''}")
    print("longest functions: " + "; ".join(f"{n} {w}" for n, w in m["functions"][:args.top]))
    print("longest CLI functions: " + "; ".join(f"{n} {w}" for n, w in m["commands"][:args.top]))
    return 1 if args.check and over else 0


if __name__ == "__main__":
    sys.exit(main())
