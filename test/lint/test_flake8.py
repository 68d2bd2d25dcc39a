# Copyright 2017 Open Source Robotics Foundation, Inc.
# Licensed under the Apache License, Version 2.0 (ament_python package template).

import pytest


ament_flake8 = pytest.importorskip('ament_flake8.main')

#: Build products and the venv, not our sources.
GENERATED = ['build', 'install', 'log', '.venv', 'runs']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = ament_flake8.main_with_errors(argv=['--exclude', *GENERATED])
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
