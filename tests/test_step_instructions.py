"""The instruction-count harness (tools/step_instructions.py) counts what it says it counts."""

import importlib.util
from pathlib import Path

import numpy as np

TOOL = Path(__file__).resolve().parents[1] / 'tools' / 'step_instructions.py'


def load_tool():
    spec = importlib.util.spec_from_file_location('step_instructions', TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_kept_step_has_four_neighbours_and_repeats_to_the_same_command():
    controller, inputs = load_tool().one_step_inputs()
    assert len(inputs[2]) == 4
    first = controller.step(*inputs)
    assert first.neighbours == 4 and first.status == 'ok' and first.solver == 'clarabel'
    # K repeats are K equal steps: the same command every time, from the same solver work.
    for _ in range(3):
        again = controller.step(*inputs)
        np.testing.assert_allclose(again.velocity_mps, first.velocity_mps, rtol=0, atol=1e-12)
        assert again.iterations == first.iterations and again.active == first.active
