"""The nodes' parameters: declared from the table of ``core/params.py``; the run's scenario."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from ..core.params import (check_run_mode, node_parameters, RUN_PARAMETERS, RunParameter,
                           scenario_sets)
from ..core.runconfig import check_run_id
from ..core.runkey import optional_run_key
from ..core.scenario import load_scenario, Scenario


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
