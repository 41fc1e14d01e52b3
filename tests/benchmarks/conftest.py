"""Fixtures of the benchmark tests: the ``benchmarks/paper_tables.py`` script as a module, a mocap folder."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

from semvol_cli.testing import mocap_folder

ROOT = Path(__file__).resolve().parents[2]


def import_script(filename: str) -> ModuleType:
    """``benchmarks/<filename>`` imported as a module (the scripts are not part of the package)."""
    name = f"{Path(filename).stem}_script"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / filename)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up while the class is made
        spec.loader.exec_module(module)
    return sys.modules[name]


@pytest.fixture(scope="session")
def paper_tables() -> ModuleType:
    """``benchmarks/paper_tables.py`` imported."""
    return import_script("paper_tables.py")


@pytest.fixture(scope="session")
def fusion_sweep() -> ModuleType:
    """``benchmarks/fusion_sweep.py`` imported."""
    return import_script("fusion_sweep.py")


@pytest.fixture(scope="session")
def mocap(tmp_path_factory) -> Path:
    """The shared mocap folder (with its MANIFEST) when present, else copies of the bundled walk."""
    return mocap_folder(tmp_path_factory.mktemp("mocap"))


@pytest.fixture(scope="session")
def pose2sim_script() -> ModuleType:
    """``benchmarks/pose2sim_agreement.py`` imported."""
    return import_script("pose2sim_agreement.py")


@pytest.fixture(scope="session")
def faults_script() -> ModuleType:
    """``benchmarks/faults.py`` imported."""
    return import_script("faults.py")


@pytest.fixture(scope="session")
def people_script() -> ModuleType:
    """``benchmarks/people_pose2sim.py`` imported."""
    return import_script("people_pose2sim.py")


@pytest.fixture(scope="session")
def identity_script() -> ModuleType:
    """``benchmarks/people_identity.py`` imported."""
    return import_script("people_identity.py")
