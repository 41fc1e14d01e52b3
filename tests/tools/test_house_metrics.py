"""``tools/house_metrics.py``: the house's six figures (issue 19) held to their limits, and the counter
itself checked on a small tree whose figures are known."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from textwrap import dedent

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def metrics():
    """``tools/house_metrics.py`` imported as a module (the tools are not part of the package)."""
    name = "house_metrics_script"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / "house_metrics.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def test_the_limits_are_the_issues(metrics):
    assert metrics.LIMITS == {"largest_subpackage_share": 0.18, "longest_function": 80, "longest_cli_command": 30,
                              "inner_imports": 10, "pure_flag_messages": 0, "config_errors": 170}


def test_the_package_is_within_the_limits(metrics):
    m = metrics.measure()
    figures = {key: m[key] for key in metrics.LIMITS}
    assert metrics.over_limits(m) == [], (f"over issue 19's limits: {figures}; longest functions "
                                          f"{m['functions'][:3]}, commands {m['commands'][:3]}, inner imports "
                                          f"{m['inner_import_sites']} (run python tools/house_metrics.py)")
    unexplained = [site for site in m["inner_import_sites"] if "# inner import:" not in site]
    assert unexplained == [], "an import of the package inside a function needs a '# inner import: <reason>' comment"


def _write(root: Path, rel: str, text: str) -> None:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dedent(text).lstrip("\n"), encoding="utf-8")


@pytest.fixture
def tree(tmp_path) -> Path:
    """A package ``pkg`` of 38 lines: ``a`` 20 (53 %), ``cli`` 8, ``(top)`` 10; its figures are counted by hand
    in the comments."""
    root = tmp_path / "pkg"
    _write(root, "__init__.py", "x = 1\n" * 10)  # 10 lines at the top
    _write(root, "a/__init__.py", "")  # 0 lines
    _write(root, "a/mod.py", '''
        import json
        from pkg.b import thing


        def five():
            """A docstring does not count."""
            x = 1
            from pkg.b import other  # inner 1
            import pkg.c  # inner 2
            from . import sibling  # inner 3
            return x


        def outer():
            def nested():
                from pkg.d import y  # inner 4: counted once, for nested
                return y
            import os  # another package: not counted
            from pkgother import z  # not counted either
            return nested
        ''')  # 20 lines; five: 5 body lines, outer: 6, nested: 2
    _write(root, "cli/cmd.py", '''
        def command():
            from pkg.a import mod  # in the CLI: not counted
            x = 1
            return x


        def short():
            return 1
        ''')  # 8 lines; command: 3 body lines
    return root


def test_the_counter_counts_a_known_tree(metrics, tree):
    m = metrics.measure(tree)
    assert m["total_lines"] == 38
    assert m["subpackages"] == {"a": 20, "(top)": 10, "cli": 8}
    assert m["largest_subpackage"] == "a" and m["largest_subpackage_share"] == pytest.approx(20 / 38)
    assert m["functions"] == [(6, "a/mod.py:outer"), (5, "a/mod.py:five"), (2, "a/mod.py:nested")]
    assert m["longest_function"] == 6 and m["longest_cli_command"] == 3
    assert m["inner_imports"] == 4
    assert [s.split(": ")[0] for s in m["inner_import_sites"]] == [
        "a/mod.py:8 five", "a/mod.py:9 five", "a/mod.py:10 five", "a/mod.py:16 nested"]
    assert metrics.over_limits(m) == ["largest_subpackage_share"]


def test_flag_names_are_counted_in_pure_modules_only(metrics, tree):
    assert metrics.measure(tree)["pure_flag_messages"] == 0
    _write(tree, "geometry/g.py", '''
        """A docstring may name --cams: not counted."""


        def f(cams, name):
            """Nor here: --level."""
            if cams < 2:
                raise ValueError(f"--cams {cams}: give 2 or more")  # counted
            if name == "a--b":
                raise ValueError("a--b and -- alone are not flags")
            raise ValueError(f"cams={cams}: the parameter, not the flag")
        ''')  # line 7 names a flag
    _write(tree, "markers.py", '''
        OPTIONS = ("--markers", "x")  # counted: what builds a message
        ''')
    _write(tree, "pipeline/p.py", '''
        def g():
            raise ValueError("--frames 3: the pipeline knows its flags")
        ''')
    m = metrics.measure(tree)
    assert m["pure_flag_messages"] == 2 and m["pure_flag_sites"] == ["geometry/g.py:7", "markers.py:1"]
    assert "pure_flag_messages" in metrics.over_limits(m)


def test_config_errors_are_counted_outside_the_cli_and_the_config_modules(metrics, tree):
    assert metrics.measure(tree)["config_errors"] == 0
    raises = """
        from pkg import errors
        from pkg.errors import ConfigError, StoreError


        def f(x):
            if x == 1:
                raise ConfigError("an option")
            if x == 2:
                raise errors.ConfigError("an option, through the module")
            if x == 3:
                raise ConfigError
            raise StoreError("a store: another kind")
        """  # ConfigError raised on lines 7, 9 and 11
    for rel in ("a/stage.py", "cli/cmd2.py", "a/config.py", "a/infer_request.py"):
        _write(tree, rel, raises)
    m = metrics.measure(tree)
    assert m["config_errors"] == 3 and m["config_error_sites"] == ["a/stage.py:7", "a/stage.py:9", "a/stage.py:11"]
    assert "config_errors" not in metrics.over_limits(m)
    m["config_errors"] = metrics.LIMITS["config_errors"] + 1
    assert "config_errors" in metrics.over_limits(m)


def test_a_long_function_and_many_inner_imports_are_over(metrics, tree):
    body = "".join(f"    from pkg.b import name{i}\n" for i in range(11)) + "".join(
        f"    x{i} = {i}\n" for i in range(70))
    (tree / "cli" / "long.py").write_text("def long():\n" + body, encoding="utf-8")  # the CLI: a long command only
    m = metrics.measure(tree)
    assert m["longest_cli_command"] == 81 and m["longest_function"] == 6 and m["inner_imports"] == 4
    (tree / "a" / "long.py").write_text("def long():\n" + body, encoding="utf-8")
    m = metrics.measure(tree)
    assert m["longest_function"] == 81 and m["inner_imports"] == 15
    assert metrics.over_limits(m) == ["largest_subpackage_share", "longest_function", "longest_cli_command",
                                      "inner_imports"]
