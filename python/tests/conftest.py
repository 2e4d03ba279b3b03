"""Shared fixtures: the `fulcrum` command line the package is checked against."""

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli():
    """Runs `fulcrum ARGS` (the binary named by FULCRUM_BIN, else the workspace's
    target/debug/fulcrum) with `stdin`, returning stdout as one JSON document, or its lines as one each."""
    exe = Path(os.environ.get("FULCRUM_BIN", REPO / "target" / "debug" / "fulcrum"))
    if not exe.is_file():
        pytest.fail(f"the fulcrum binary is not at {exe}: build it (cargo build) or set FULCRUM_BIN")

    def run(*args, stdin=""):
        out = subprocess.run([str(exe), *args], input=stdin, capture_output=True, text=True, check=False)
        if out.returncode != 0:
            raise AssertionError(f"fulcrum {' '.join(args)} failed ({out.returncode}): {out.stderr}")
        try:
            return [json.loads(out.stdout)]
        except json.JSONDecodeError:
            return [json.loads(line) for line in out.stdout.splitlines() if line.strip()]

    return run
