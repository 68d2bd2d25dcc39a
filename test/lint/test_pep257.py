# Copyright 2015 Open Source Robotics Foundation, Inc.
# Licensed under the Apache License, Version 2.0 (ament_python package template).

import pytest


ament_pep257 = pytest.importorskip('ament_pep257.main')

#: Build products and the venv, not our sources.
GENERATED = ['build', 'install', 'log', '.venv', 'runs']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = ament_pep257.main(argv=['.', 'test', '--exclude', *GENERATED])
    assert rc == 0, 'Found code style errors / warnings'
