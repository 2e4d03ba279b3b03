"""The examples run as a user runs them, on a few steps."""

import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_random_policy_prints_every_rate():
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "random_policy.py"),
         "--steps", "40", "--num-envs", "4", "--frame-skip", "2"],
        capture_output=True, text=True, check=False, timeout=600,
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "fulcrum/Reach-v0, frame_skip=2: 40 steps" in text, text
    rates = [float(r.replace(",", "")) for r in re.findall(r"([\d,]+) servo cycles/s", text)]
    # One env, the core alone, the vector env, and the vector env on one thread.
    assert len(rates) == 4 and all(r > 0 for r in rates), text
    gain = re.search(r"\(([\d.]+) times faster on (\d+)\)", text)
    assert gain and float(gain.group(1)) > 0, text
