"""The code keeps the project's lint (ruff.toml): a test, so that CI holds every commit to it."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_code_passes_the_projects_lint():
    result = subprocess.run([sys.executable, '-m', 'ruff', 'check', '--no-cache',
                             'ros_ws/src', 'tests', 'tools'],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
