"""Print a pinned requirements lock from a `pip install --dry-run --report` JSON file.

The project names are taken from the wheel file names: the ROS wheels' metadata names
(e.g. ``action_msgs``) differ from their index names (``ros-action-msgs``), and only the
index names install the right packages.
"""

import json
import sys


def main(report_path: str) -> None:
    with open(report_path) as f:
        report = json.load(f)
    pins = set()
    for item in report['install']:
        filename = item['download_info']['url'].rsplit('/', 1)[-1]
        name = filename.split('-')[0].replace('_', '-').lower()
        pins.add(f'{name}=={item["metadata"]["version"]}')
    print('# Full pinned lock of requirements.in for Python 3.11 (generated: make lock).')
    print('\n'.join(sorted(pins)))


if __name__ == '__main__':
    main(sys.argv[1])
