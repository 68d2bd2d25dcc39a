#!/usr/bin/env python3
"""Write the table of run parameters (mas_sync_ros/core/params.py) into docs/architecture.md."""

import argparse
from pathlib import Path
import sys

from mas_sync_ros.core.params import with_table

DOCUMENT = Path(__file__).resolve().parents[1] / 'docs' / 'architecture.md'


def main() -> int:
    """Rewrite the table; with ``--check`` only say whether it is current (status 1 if not)."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument('--check', action='store_true', help='change nothing; exit 1 if stale')
    args = p.parse_args()
    text = DOCUMENT.read_text()
    new = with_table(text)
    if args.check:
        if new != text:
            print(f'{DOCUMENT}: the table of run parameters is stale; run {sys.argv[0]}')
            return 1
        return 0
    DOCUMENT.write_text(new)
    return 0


if __name__ == '__main__':
    sys.exit(main())
