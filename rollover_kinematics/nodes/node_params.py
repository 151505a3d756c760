"""The parameters of the stream nodes: declared specs, --help text, checks.

Every node declares its own `Param`s plus `COMMON_PARAMS`; the reconstruction parameters
(core/params.py) are declared by the conditioner and the integrator with their defaults
and descriptions, so one ROS 2 parameter file (io/params.py) serves the batch command
and every node. A parameter that no node knows is refused (a typo would else be silent).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rollover_kinematics.core.params import PARAM_DESCRIPTIONS, PARAM_NAMES, ReconstructionParams
from rollover_kinematics.errors import NodeError, ParamError

TICK_PERIOD_S = 0.002      # a stream node's tick unless tick_s says otherwise, s

ROS_PARAMS = ('use_sim_time', 'start_type_description_service')   # rclpy's own


class Param:
    """A declared parameter: name, default, description (also used by --help); `ptype`
    'string_array' or 'double' for a typed parameter (an empty default does not tell
    its type), None for a dynamically typed one."""

    def __init__(self, name: str, default: Any, description: str, ptype: str | None = None):
        self.name, self.default, self.description, self.ptype = name, default, description, ptype


def reconstruction_param_specs() -> list[Param]:
    """The reconstruction parameters (core/params.py) with their defaults."""
    defaults = ReconstructionParams()
    specs = []
    for name in PARAM_NAMES:
        value = getattr(defaults, name)
        if isinstance(value, tuple):
            value = [float(v) for v in value]
        specs.append(Param(name, value, PARAM_DESCRIPTIONS[name]))
    return specs


COMMON_PARAMS = [
    Param('exit_at_end', False, 'exit once the end of the stream has been handled '
                                '(as `rollover-kinematics run` does); else wait for a new stream'),
    Param('end_timeout_s', 10.0, 'after the end-of-stream message, how long to wait for '
                                 'missing samples before reporting them lost, s'),
]


#: the conditioner's and the integrator's stream processing (imu_pipeline declares them once)
PROCESSING_PARAMS = [
    Param('live_pace', 0.0, 'live streams: publish no faster than this many seconds of '
                            'stamps per second of wall time, so that a backlog (the bias '
                            "window's results, a stall) is spread over time for shallow "
                            'keep-last readers (0 = as fast as flow control allows; run '
                            'sets 1.5 x --rate when --rate > 0)'),
    Param('batch_size', 2000, 'take and process at most this many samples per tick'),
    Param('tick_s', TICK_PERIOD_S, 'take, process and publish every this many s (a longer tick '
                           'costs less CPU per sample and adds up to a tick of latency; '
                           'run --layout single sets 0.005 when live)'),
    Param('max_in_flight', 3000, 'at most this many output samples sent and not yet taken '
                                 'downstream (< the data depth, 4000): the rest waits; no '
                                 'input is taken while more than half are in flight'),
    Param('gap_limit_s', 0.0, 'report stamp steps longer than this as gaps (0 = 1.5 x the '
                              'median step)'),
    # nodes/subscriber_gate.py
    Param('wait_for_subscribers', [], "output topics ('TOPIC', or 'TOPIC=N' for N) that "
                                      'must each have 1 (N) matched subscriptions before '
                                      'the node takes input and reports progress (so a '
                                      'player waiting for it starts only then); topics '
                                      'the node does not publish are ignored',
          'string_array'),
    Param('wait_for_subscribers_s', 60.0, 'wait_for_subscribers: give up after this long, '
                                          's (exit status 2, naming the topic)'),
]


def with_common(specs: Sequence[Param]) -> list[Param]:
    """`specs` and the `COMMON_PARAMS` they do not declare themselves."""
    own = {p.name for p in specs}
    return list(specs) + [p for p in COMMON_PARAMS if p.name not in own]


def help_text(prog: str, description: str, params: Sequence[Param]) -> str:
    lines = [f'usage: {prog} [--help] [--ros-args -p NAME:=VALUE ... '
             f'--params-file FILE -r FROM:=TO ...]', '', description, '', 'parameters:']
    for p in params:
        lines.append(f'  {p.name} (default {p.default!r}): {p.description}')
    return '\n'.join(lines)


def declare(node, spec: Param) -> Any:
    """Declare `spec` on the rclpy `node`; its value as a plain Python value (lists, not
    arrays). A value of the wrong type is rclpy's ParameterException."""
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType
    types = {'string_array': ParameterType.PARAMETER_STRING_ARRAY,
             'double': ParameterType.PARAMETER_DOUBLE}
    descriptor = ParameterDescriptor(description=spec.description)
    if spec.ptype in types:
        from rclpy.parameter import Parameter
        descriptor.type = types[spec.ptype]
        default = spec.default if spec.default else (
            Parameter.Type.STRING_ARRAY if spec.ptype == 'string_array'
            else Parameter.Type.DOUBLE)
        value = node.declare_parameter(spec.name, default, descriptor)
    else:
        descriptor.dynamic_typing = True
        value = node.declare_parameter(spec.name, spec.default, descriptor)
    value = value.value
    if value is None and spec.ptype == 'string_array':
        return []
    if hasattr(value, 'tolist'):
        value = value.tolist()
    elif isinstance(value, (tuple,)) or type(value).__name__ == 'array':
        value = list(value)
    return value


def check_overrides(overrides: Mapping[str, Any], specs: Sequence[Param]) -> None:
    """NodeError for a parameter given to the node that no node of the package knows."""
    from rollover_kinematics.io.params import NODE_PARAM_NAMES
    known = set(PARAM_NAMES) | set(NODE_PARAM_NAMES) | {s.name for s in specs} | set(ROS_PARAMS)
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise NodeError(f'unknown parameter {unknown[0]!r} '
                        f'(known: {", ".join(sorted(known))})')


def reconstruction_params(values: Mapping[str, Any], where: str) -> ReconstructionParams:
    """The reconstruction parameters among `values`, checked (NodeError naming `where`)."""
    from rollover_kinematics.io.params import params_from_mapping
    try:
        params, _ = params_from_mapping({name: values[name] for name in PARAM_NAMES}, where)
    except ParamError as error:
        raise NodeError(str(error)) from None
    return params


def number(values: Mapping[str, Any], name: str, minimum: float | None = None) -> float:
    """Parameter `name` as a float (NodeError unless a number >= `minimum`)."""
    value = values[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise NodeError(f'parameter {name!r} must be a number, got {value!r}')
    if minimum is not None and value < minimum:
        raise NodeError(f'parameter {name!r} must be >= {minimum}, got {value!r}')
    return float(value)


def tick_period(values: Mapping[str, Any]) -> float:
    """`tick_s` (PROCESSING_PARAMS), s: NodeError unless in [0.001, 0.1]."""
    tick_s = number(values, 'tick_s', 0.001)
    if tick_s > 0.1:
        raise NodeError(f"parameter 'tick_s' must be at most 0.1 s, got {tick_s:g}")
    return tick_s
