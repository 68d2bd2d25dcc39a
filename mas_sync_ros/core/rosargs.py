"""
What a ROS 2 command line says about a node before the node exists (no rclpy).

A node's namespace is fixed when it is created and its parameters are read only afterwards,
so a follower started in ``/`` (``ros2 run mas_sync_ros follower --ros-args -p agent_id:=3``)
reads its ``agent_id`` here to take ``/agent_03``.  Only what a user writes is understood:
``-p``/``--param`` pairs, ``--params-file`` files (the ``/**``, ``/**/NODE``, ``NODE`` and
``/*/NODE`` sections) and ``-r``/``--remap`` rules of ``__ns``; anything else is left to rcl.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Sequence, Tuple

from .errors import ScenarioError
from .safe_input import load_yaml

ROS_ARGS_START = '--ros-args'
ROS_ARGS_END = '--'
PARAM_FLAGS = ('-p', '--param')
REMAP_FLAGS = ('-r', '--remap')
PARAMS_FILE_FLAG = '--params-file'
#: Flags of ``--ros-args`` that take a value this module does not read.
OTHER_VALUE_FLAGS = ('-e', '--enclave', '--log-level', '--log-config-file')


def _ros_pairs(argv: Sequence[str]) -> list:
    """``(flag, value)`` of every flag with a value inside ``--ros-args`` sections."""
    pairs, inside, k = [], False, 0
    argv = list(argv)
    while k < len(argv):
        arg = argv[k]
        if arg == ROS_ARGS_START:
            inside = True
        elif arg == ROS_ARGS_END:
            inside = False
        elif inside and k + 1 < len(argv) and arg in (
                PARAM_FLAGS + REMAP_FLAGS + (PARAMS_FILE_FLAG,) + OTHER_VALUE_FLAGS):
            pairs.append((arg, argv[k + 1]))
            k += 1
        k += 1
    return pairs


def _file_value(path: str, node: str, name: str) -> Optional[Any]:
    """Return parameter ``name`` of node ``node`` in a params file (None: not there)."""
    try:
        data = load_yaml(Path(path).read_text(encoding='utf-8'), path)
    except (OSError, UnicodeDecodeError, ScenarioError):
        return None  # rcl reports an unreadable file itself
    if not isinstance(data, dict):
        return None
    value = None
    for key in ('/**', f'/**/{node}', f'/*/{node}', node, f'/{node}'):
        section = data.get(key)
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        if isinstance(params, dict) and name in params:
            value = params[name]
    return value


def node_options(argv: Sequence[str], node: str, name: str) -> Tuple[Optional[Any], bool]:
    """
    Return ``(value of parameter name, whether a namespace is given)`` from a command line.

    Parameters
    ----------
    argv : sequence of str
        The process's arguments (or a node's ``cli_args``).
    node : str
        The node's name (for node-prefixed ``node:name:=value`` and params-file sections).
    name : str
        The parameter to read.

    Returns
    -------
    tuple
        The parameter's value as given (``-p`` text parsed as YAML; a later ``-p`` wins over
        a file), None if not given; and whether an ``__ns`` remap applies to the node.

    """
    value, from_flag, namespaced = None, False, False
    for flag, arg in _ros_pairs(argv):
        if flag in REMAP_FLAGS and ':=' in arg:
            target = arg.split(':=', 1)[0]
            if target in ('__ns', f'{node}:__ns'):
                namespaced = True
        elif flag in PARAM_FLAGS and ':=' in arg:
            key, text = arg.split(':=', 1)
            if key in (name, f'{node}:{name}'):
                try:
                    value, from_flag = load_yaml(text, f'-p {key}'), True
                except ScenarioError:
                    value, from_flag = text, True
        elif flag == PARAMS_FILE_FLAG and not from_flag:
            in_file = _file_value(arg, node, name)
            if in_file is not None:
                value = in_file
    return value, namespaced
