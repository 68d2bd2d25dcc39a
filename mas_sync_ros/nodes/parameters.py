"""The nodes' parameters: declared from the table of ``core/params.py``; the run's scenario."""

from __future__ import annotations

import sys
from typing import Any, Dict, Optional, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from ..core.configdigest import check_run_id
from ..core.params import (check_run_mode, node_parameters, RUN_PARAMETERS, RunParameter,
                           scenario_sets)
from ..core.rosargs import node_options
from ..core.runkey import optional_run_key
from ..core.scenario import load_scenario, MAX_AGENTS, Scenario
from ..ros.topics import agent_namespace


def descriptor(p: RunParameter) -> ParameterDescriptor:
    """Return the ParameterDescriptor of an entry: its text, range, choices, read-only."""
    desc = ParameterDescriptor(description=p.text, read_only=not p.writable)
    if p.choices:
        desc.additional_constraints = f"one of {', '.join(p.choices)}"
    span = p.declared_range()
    if span is not None and p.kind is int:
        desc.integer_range = [IntegerRange(from_value=int(span[0]), to_value=int(span[1]),
                                           step=1)]
    elif span is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(span[0]),
                                                        to_value=float(span[1]), step=0.0)]
    return desc


def declare_run_parameters(node: Node, kind: str) -> Scenario:
    """
    Declare every parameter the table gives node ``kind``; return the run's scenario.

    Every node of a run declares the run-wide ones (``scenario``, ``seed``, ``mode``, the
    scenario overrides, ``run_id``, ``run_key_file``), so that one params file (``/**:``)
    configures them all and each can tell whether it agrees with its clock
    (``check_configuration``).  The scenario is loaded with the overrides the parameters
    make, in sampled mode.  The run's key is read here, once, into ``node.run_key`` (None:
    no key); a bad key file raises RunKeyError (one FATAL line, exit 2).
    """
    for p in node_parameters(kind):
        node.declare_parameter(p.name, p.default, descriptor(p))
    check_run_id(node.get_parameter('run_id').value)
    node.run_key = optional_run_key(node.get_parameter('run_key_file').value)
    mode = check_run_mode(node.get_parameter('mode').value)
    sets = scenario_sets({p.name: node.get_parameter(p.name).value for p in RUN_PARAMETERS
                          if p.key is not None}, mode)
    return load_scenario(node.get_parameter('scenario').value, sets + ['mode=sampled'])


def agent_namespace_of(options: Dict[str, Any], node: str,
                       global_args: Optional[Sequence[str]] = None,
                       grouped_by: Optional[str] = None,
                       zero_is: Optional[str] = None) -> Optional[str]:
    """
    Return ``/agent_XX`` for a one-agent node the command line gives no namespace, else None.

    REP 135: a node of a run lives in a namespace; started in '/' (``ros2 run ... -p
    agent_id:=3`` as written) it takes its agent's.  A node's namespace is fixed when it is
    created, its parameters are read only afterwards: ``agent_id`` (and ``grouped_by``, a
    parameter that makes the node host several agents, e.g. ``first_agent``) and any
    ``__ns`` remap are read from the node options (``namespace``, ``parameter_overrides``,
    ``cli_args``) and the process's arguments (``global_args``, default ``sys.argv``) by
    :func:`~mas_sync_ros.core.rosargs.node_options`, without a node.  ``zero_is``: the
    namespace of ``agent_id`` 0 (the plant node's: the leader's plant in ``/leader``).
    """
    if options.get('namespace'):
        return None
    argv = []
    if options.get('use_global_arguments', True):
        argv += list(sys.argv if global_args is None else global_args)
    argv += list(options.get('cli_args') or [])
    agent_id, namespaced = node_options(argv, node, 'agent_id')
    grouped = None if grouped_by is None else node_options(argv, node, grouped_by)[0]
    for param in options.get('parameter_overrides') or ():
        if param.name == 'agent_id':
            agent_id = param.value
        elif param.name == grouped_by:
            grouped = param.value
    if namespaced or grouped:
        return None
    if zero_is is not None and agent_id == 0 and not isinstance(agent_id, bool):
        return zero_is
    if isinstance(agent_id, bool) or not isinstance(agent_id, int) or \
            not 1 <= agent_id <= MAX_AGENTS:
        agent_id = 1  # the parameter refuses it below, with rclpy's own message
    return agent_namespace(agent_id)
