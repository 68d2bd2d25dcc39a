#!/usr/bin/env python3
"""
Write config/foxglove_layout.json, the Foxglove layout of the live view and the bag.

    .venv/bin/python scripts/make_foxglove_layout.py [--agents 30] [--out FILE]

The file is generated from :func:`mas_sync_ros.ros.live.foxglove_layout` (``foxglove-sdk``'s
``foxglove.layouts``); ``test/unit/test_live.py`` checks that the shipped file is its output.
"""

import argparse
from pathlib import Path
import sys

from mas_sync_ros.ros.live import foxglove_layout, LAYOUT_FILE

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    """Write the layout file."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[1].strip())
    p.add_argument('--agents', type=int, default=30, help='agents plotted (default 30)')
    p.add_argument('--out', default=str(REPO / 'config' / LAYOUT_FILE))
    args = p.parse_args()
    Path(args.out).write_text(foxglove_layout(args.agents))
    print(args.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
