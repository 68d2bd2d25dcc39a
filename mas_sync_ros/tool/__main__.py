"""``python -m mas_sync_ros.tool``: the ``mas-sync`` command (tool/cli.py)."""

import sys

from .cli import main

sys.exit(main())
