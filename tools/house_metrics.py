"""The six figures of the package's architecture (issue 19), measured with ``ast``.

* the share of ``semvol_cli/``'s lines held by its largest first-level subpackage;
* the longest function body (lines), outside the CLI and inside it (command bodies);
* imports of the package's own modules made inside functions outside ``cli/``;
* lines of the pure-computation modules (:data:`PURE`) whose strings name a CLI flag (``--something``;
  docstrings aside): pure computation names its parameters in its errors, the CLI alone words flags;
* ``raise ConfigError`` statements outside ``cli/`` and the config modules (:func:`is_config_module`): an error
  about a store, a model file, a capture, a calibration, keypoints, a motion clip or an array's shape raises
  that kind (``errors.py``), a parameter of pure computation out of its range ``ParameterError``; ``ConfigError``
  is for an option or a configuration value.

Prints them with the limits; ``--check`` exits 1 when a figure is over its limit.

Run: ``python tools/house_metrics.py [--check] [--top 5]``
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "semvol_cli"
LIMITS = {"largest_subpackage_share": 0.18, "longest_function": 80, "longest_cli_command": 30, "inner_imports": 10,
          "pure_flag_messages": 0, "config_errors": 170}
#: the pure-computation modules (first-level subpackages, or modules at the top) whose errors name no CLI flag
PURE = ("geometry", "imaging", "volume", "models", "metrics", "synth", "markers.py", "joints.py")
#: a CLI flag in a message: ``--`` then a letter, not inside a word (``a--b``) or a longer dash run
FLAG = re.compile(r"(?<![\w-])--[a-z]")


def is_config_module(rel: Path) -> bool:
    """Whether the module at ``rel`` (relative to the package) parses and checks options or configs: a
    ``config.py`` or a ``*_request.py`` (what a command asks for), where ``ConfigError`` is the kind to raise."""
    return rel.name == "config.py" or rel.name.endswith("_request.py")


def _config_error_raises(tree: ast.AST) -> list[int]:
    """Lines of the ``raise ConfigError(...)`` (or ``raise ConfigError``, ``errors.ConfigError``) statements."""
    def named(node: ast.AST) -> bool:
        node = node.func if isinstance(node, ast.Call) else node
        return (isinstance(node, ast.Name) and node.id == "ConfigError") or (
            isinstance(node, ast.Attribute) and node.attr == "ConfigError")
    return sorted(node.lineno for node in ast.walk(tree)
                  if isinstance(node, ast.Raise) and node.exc is not None and named(node.exc))


def _body_lines(node: ast.AST) -> int:
    body = node.body  # type: ignore[attr-defined]
    first = body[0]
    if isinstance(first, ast.Expr) and isinstance(getattr(first, "value", None), ast.Constant) and len(body) > 1:
        first = body[1]  # the docstring does not count
    return node.end_lineno - first.lineno + 1  # type: ignore[attr-defined]


def _is_package_import(node: ast.AST, package: str) -> bool:
    """Whether ``node`` imports one of ``package``'s own modules (absolute or relative)."""
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] == package
    if isinstance(node, ast.Import):
        return any(alias.name.split(".")[0] == package for alias in node.names)
    return False


def _inner_imports(tree: ast.AST, package: str) -> list[tuple[int, str]]:
    """``(line, enclosing function)`` of each import of ``package`` inside a function, each statement once
    (the innermost function of a nested one)."""
    found: dict[int, tuple[int, str]] = {}
    for node in ast.walk(tree):  # outer functions come first: inner ones overwrite their own statements
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if sub is not node and _is_package_import(sub, package):
                    found[id(sub)] = (sub.lineno, node.name)
    return sorted(found.values())


def _flag_strings(tree: ast.AST) -> list[int]:
    """Lines (each once) of the strings, f-string parts too, that name a CLI flag: in messages of errors and
    warnings or in what builds them; docstrings do not count."""
    docs = {id(node.body[0].value) for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body
            and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant)}
    return sorted({node.lineno for node in ast.walk(tree) if isinstance(node, ast.Constant)
                   and isinstance(node.value, str) and id(node) not in docs and FLAG.search(node.value)})


def measure(root: Path = ROOT) -> dict:
    """The six figures of the package at ``root`` (its folder name is the package's import name).

    Returns a dict: ``total_lines``, ``subpackages`` (lines by first-level subpackage, "(top)" for the
    modules directly under ``root``), ``largest_subpackage`` and its ``largest_subpackage_share``,
    ``functions`` and ``commands`` (``(body lines, "path:name")``, longest first; ``cli/`` functions are
    commands), ``longest_function``, ``longest_cli_command``, ``inner_imports`` (imports of the package's
    own modules inside functions outside ``cli/``), ``inner_import_sites`` (``"path:line function:
    source line"`` each), ``pure_flag_messages`` (lines of :data:`PURE` modules whose strings name a CLI
    flag, docstrings aside), ``pure_flag_sites`` (``"path:line"`` each), ``config_errors`` (``raise ConfigError``
    statements outside ``cli/`` and the config modules, :func:`is_config_module`) and ``config_error_sites``
    (``"path:line"`` each).
    """
    root = Path(root)
    package = root.name
    lines: Counter[str] = Counter()
    funcs, commands, inner, flags, configs = [], [], [], [], []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        text = path.read_text(encoding="utf-8")
        source = text.splitlines()
        lines[rel.parts[0] if len(rel.parts) > 1 else "(top)"] += len(source)
        tree = ast.parse(text)
        in_cli = rel.parts[0] == "cli"
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                (commands if in_cli else funcs).append((_body_lines(node), f"{rel.as_posix()}:{node.name}"))
        if rel.parts[0] in PURE:
            flags += [f"{rel.as_posix()}:{line}" for line in _flag_strings(tree)]
        if not (in_cli or is_config_module(rel)):
            configs += [f"{rel.as_posix()}:{line}" for line in _config_error_raises(tree)]
        if not in_cli:
            inner += [f"{rel.as_posix()}:{line} {name}: {source[line - 1].strip()}"
                      for line, name in _inner_imports(tree, package)]
    total = sum(lines.values())
    pkg, pkg_lines = max(((k, v) for k, v in lines.items() if k != "(top)"), key=lambda kv: kv[1])
    return {"total_lines": total, "subpackages": dict(lines.most_common()),
            "largest_subpackage": pkg, "largest_subpackage_share": pkg_lines / total,
            "functions": sorted(funcs, reverse=True), "commands": sorted(commands, reverse=True),
            "longest_function": max(funcs, default=(0, ""))[0],
            "longest_cli_command": max(commands, default=(0, ""))[0],
            "inner_imports": len(inner), "inner_import_sites": inner,
            "pure_flag_messages": len(flags), "pure_flag_sites": flags,
            "config_errors": len(configs), "config_error_sites": configs}


def over_limits(m: dict) -> list[str]:
    """The figures of :func:`measure`'s ``m`` that are over :data:`LIMITS`."""
    return [key for key, limit in LIMITS.items() if m[key] > limit]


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
            ("inner_imports", f"{m['inner_imports']}", f"<= {LIMITS['inner_imports']}"),
            ("pure_flag_messages", f"{m['pure_flag_messages']} (flag names in pure modules' errors)",
             f"<= {LIMITS['pure_flag_messages']}"),
            ("config_errors", f"{m['config_errors']} (raise ConfigError outside cli/ and the config modules)",
             f"<= {LIMITS['config_errors']}")]
    over = over_limits(m)
    for key, value, limit in rows:
        print(f"{key:26s} {value:60s} limit {limit}{'   OVER' if key in over else ''}")
    print("longest functions: " + "; ".join(f"{n} {w}" for n, w in m["functions"][:args.top]))
    print("longest CLI functions: " + "; ".join(f"{n} {w}" for n, w in m["commands"][:args.top]))
    if m["inner_import_sites"]:
        print("inner imports:\n  " + "\n  ".join(m["inner_import_sites"]))
    by_module = Counter(site.rsplit(":", 1)[0] for site in m["config_error_sites"])
    print("raise ConfigError by module: " + "; ".join(f"{n} {w}" for w, n in by_module.most_common(args.top)))
    if m["pure_flag_sites"]:
        print("flag names in pure modules' errors:\n  " + "\n  ".join(m["pure_flag_sites"]))
    return 1 if args.check and over else 0


if __name__ == "__main__":
    sys.exit(main())
