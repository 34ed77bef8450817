"""The search counter (tools/search_iterations.py) counts every search the planners made."""

import json
import subprocess
import sys

from tests.tool_kit import TOOLS, load_tool


def test_every_search_of_every_plan_is_counted_once(tmp_path):
    tool = load_tool('search_iterations')
    # A budget of one iteration: a search finds a path only if the straight way is open.
    result = tool.measure(1, [2], 1, ['decentralized'], duration_s=4.0)
    assert result['runs'] == 1 and result['budget'] == 1
    assert result['searches'] == result['found'] + result['found_none']
    assert result['found'] > 0 and result['found_none'] > 0
    assert result['found_iterations_longest'] == 1
    # Given more, every search of the same run's first plans finds its path.
    assert tool.measure(1, [2], 4000, ['decentralized'], duration_s=1.0)['found_none'] == 0


def test_the_command_prints_and_writes_the_same_figures(tmp_path):
    out = tmp_path / 'searches.json'
    done = subprocess.run([sys.executable, str(TOOLS / 'search_iterations.py'), '--seeds', '1',
                           '--sizes', '2', '--controllers', 'centralized', '--duration', '1',
                           '--json', str(out)], capture_output=True, text=True, check=True)
    written = json.loads(out.read_text())
    assert (f'{written["searches"]} searches with a budget of 20000 iterations: '
            f'{written["found"]} found a path') in done.stdout
    assert f'the longest {written["found_iterations_longest"]}' in done.stdout
