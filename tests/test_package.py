"""The environment defaults the package sets on import (:data:`semvol_cli.ENVIRONMENT_DEFAULTS`)."""

from __future__ import annotations

import os
import subprocess
import sys

from semvol_cli import ENVIRONMENT_DEFAULTS


def _environment_after_import(env: dict[str, str]) -> str:
    code = "import os, semvol_cli; print(os.environ.get('OMP_WAIT_POLICY'))"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_openmp_threads_sleep_when_idle_unless_the_user_chose():
    assert ENVIRONMENT_DEFAULTS == {"OMP_WAIT_POLICY": "PASSIVE"}
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    assert _environment_after_import(env) == "PASSIVE"
    assert _environment_after_import({**env, "OMP_WAIT_POLICY": "ACTIVE"}) == "ACTIVE"
