"""The offline tool: the ``mas-sync`` command (simulate, design, report, compare)."""
