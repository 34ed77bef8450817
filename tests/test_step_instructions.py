"""The instruction-count harness (tools/step_instructions.py) counts what it says it counts."""

import subprocess
import sys

import numpy as np

from tests.tool_kit import TOOLS, load_tool

TOOL = TOOLS / 'step_instructions.py'


def test_the_kept_step_has_four_neighbours_and_repeats_to_the_same_command():
    controller, inputs = load_tool('step_instructions').one_step_inputs()
    assert len(inputs[2]) == 4
    first = controller.step(*inputs)
    assert first.neighbours == 4 and first.status == 'ok' and first.solver == 'clarabel'
    # K repeats are K equal steps: the same command every time, from the same solver work.
    for _ in range(3):
        again = controller.step(*inputs)
        np.testing.assert_allclose(again.velocity_mps, first.velocity_mps, rtol=0, atol=1e-12)
        assert again.iterations == first.iterations and again.active == first.active


def test_a_run_count_of_nothing_is_refused_by_name():
    for args in (['--run', '0'], ['--run', '5', '--drones', '0']):
        done = subprocess.run([sys.executable, str(TOOL), *args], capture_output=True,
                              text=True)
        assert done.returncode == 2 and '--run must be > 0 s and --drones >= 1' in done.stderr
