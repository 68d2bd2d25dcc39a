"""
Modules the tests share that are not tests: an oracle, clients, scaffolds.

``test/`` is on ``sys.path`` (``pythonpath`` in setup.cfg), so a test imports them as
``support.NAME`` from any layer folder.
"""
