"""Shared pieces of the process-level tests: run the `follow-fleet` operator CLI against a running SIL."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sim_hil.sil.run import FLEET


@pytest.fixture
def fleet_cli():
    def run(sil, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
        argv = [
            sys.executable,
            "-m",
            "fleet.cli",
            *args,
            "--connect",
            sil.coordinator_endpoint,
            "--fleet",
            FLEET,
        ]
        return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)

    return run
