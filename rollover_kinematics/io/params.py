"""Parameter files in ROS 2 layout, shared by the batch command and the nodes.

    /**:                      # or a node name, e.g. kinematics_integrator
      ros__parameters:
        gravity: 9.80665
        ...

Every section's `ros__parameters` is read, in file order: a later section's value wins, as
in the nodes (rclpy applies the sections that match a node in the order of the file).
Reconstruction keys become a `ReconstructionParams`; keys that only nodes use are
accepted and returned separately; any other key, or a value of the wrong type, is an
error naming the file, the section, the line and the key.

The file is read as ROS 2 reads it (rcl_yaml_param_parser, the parser of `--params-file`),
so that `reconstruct` accepts and refuses what the nodes do; ruamel.yaml's safe (pure) parser
gives the YAML events and `rcl_value` types each value as rcl does, not as YAML 1.1 or 1.2
would: unquoted Y/yes/on/true/... are booleans, then anything C's strtol takes whole is an
integer (0x1F, 010 = 8), then anything strtod takes whole is a float (5e-2, .5, inf,
.nan), else a string (null and ~ too); quoted or !!str values are strings. Also as rcl:
several documents are merged; nested mappings under ros__parameters give dotted names
(`a: {b: 1}` is `a.b`); node names may nest (`ns: {node: {ros__parameters: ...}}`); an
empty list or mapping is "not set" (None here); refused: a key without a value, a list
mixing types (`[0, 0.3]`: write 0.0), aliases, a file that is not UTF-8 (or UTF-16 with a
byte-order mark). Stricter than rcl, which takes one of the values silently: a key given
twice, a list inside a list, a file that is a single value instead of a mapping.
"""
from __future__ import annotations

import dataclasses
import math
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rollover_kinematics.core.params import PARAM_NAMES, ReconstructionParams
from rollover_kinematics.errors import ParamError, add_context

# Keys read by the streaming nodes only (the batch command ignores them).
NODE_PARAM_NAMES = frozenset({
    'use_sim_time', 'bag', 'topics', 'imu_topic', 'rate', 'start_offset_s', 'loop', 'clock',
    'wait_for_subscribers_s', 'filter_mode', 'filter_lag_s', 'publish_rate_hz', 'output',
    'batch_size', 'overwrite', 'gap_limit_s', 'chunk_size', 'max_in_flight', 'end_timeout_s',
    'exit_at_end', 'wait_for_nodes', 'causal_alignment', 'sample_rate_hz', 'record', 'log_time',
    'address', 'backlog_s', 'message_backlog_size', 'linger_s', 'wait_for_client_s',  # bridge
    'live_pace', 'wait_for_subscribers', 'play_rate', 'wait_for_nodes_s', 'tick_s', 'play_bag',
    'ack_topics', 'ack_window',
})


def _number(source: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParamError(f'{source}: parameter {key!r} must be a number, got {value!r}')
    return float(value)


def _vector(source: str, key: str, value: Any, length: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise ParamError(f'{source}: parameter {key!r} must be a list of {length} numbers, '
                         f'got {value!r}')
    return tuple(_number(source, f'{key}[{i}]', v) for i, v in enumerate(value))


def _numbers(source: str, key: str, value: Any) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)):
        raise ParamError(f'{source}: parameter {key!r} must be a list of numbers, got {value!r}')
    return tuple(_number(source, f'{key}[{i}]', v) for i, v in enumerate(value))


def _texts(source: str, key: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ParamError(f'{source}: parameter {key!r} must be a list of strings, got {value!r}')
    return tuple(value)


def _flag(source: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ParamError(f'{source}: parameter {key!r} must be true or false, got {value!r}')
    return value


def _text(source: str, key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ParamError(f'{source}: parameter {key!r} must be a string, got {value!r}')
    return value


_CONVERTERS = {
    'gravity': _number,
    'initial_orientation_mode': _text,
    'initial_orientation_rpy_deg': lambda s, k, v: _vector(s, k, v, 3),
    'initial_velocity_world': lambda s, k, v: _vector(s, k, v, 3),
    'bias_window_s': lambda s, k, v: _vector(s, k, v, 2),
    'accel_cfc': _number,
    'gyro_cfc': _number,
    'integrator': _text,
    'max_gap_s': _number,
    'imu_position_base': lambda s, k, v: _vector(s, k, v, 3),
    'point_names': _texts,
    'point_positions_base': _numbers,
    'validation_accel_topic': _text,
    'validation_accel_position_base': lambda s, k, v: _vector(s, k, v, 3),
    'vehicle_dimensions_m': lambda s, k, v: _vector(s, k, v, 3),
    'end_condition': _text,
    'end_window_s': _numbers,            # [] or 2: checked by ReconstructionParams
    'final_position_world': _numbers,    # [] or 3: checked by ReconstructionParams
    'rest_attitude_warn_deg': _number,
    'accel_offset': _text,               # window | none: checked by ReconstructionParams
    'gyro_offset': _text,
    'accel_offset_warn_m_s2': _number,
    'gyro_offset_warn_deg_s': _number,
    'allow_stuck': _flag,
    'allow_out_of_range': _flag,
}
assert set(_CONVERTERS) == set(PARAM_NAMES)


def params_from_mapping(values: Mapping[str, Any], source: str = 'parameters',
                        base: ReconstructionParams | None = None,
                        lines: Mapping[str, int] | None = None
                        ) -> tuple[ReconstructionParams, dict[str, Any]]:
    """Reconstruction params (over `base`) and the node-only values from a flat mapping
    (`lines`: the line of each key in the file, for the errors)."""
    updates: dict[str, Any] = {}
    node_values: dict[str, Any] = {}
    for key, value in values.items():
        where = f'{source} line {lines[key]}' if lines and key in lines else source
        if key in _CONVERTERS and value is None:
            raise ParamError(f'{where}: parameter {key!r} is empty ([] or {{}}), which ROS 2 '
                             f'reads as not set; give a value or leave the key out')
        if key in _CONVERTERS:
            updates[key] = _CONVERTERS[key](where, key, value)
        elif key in NODE_PARAM_NAMES:
            node_values[key] = value
        else:
            known = ', '.join(sorted(set(PARAM_NAMES) | NODE_PARAM_NAMES))
            raise ParamError(f'{where}: unknown parameter {key!r} (known: {known})')
    try:
        params = dataclasses.replace(base or ReconstructionParams(), **updates)
    except ParamError as error:
        raise add_context(error, source) from None
    return params, node_values


_TRUE = frozenset('Y y yes Yes YES true True TRUE on On ON'.split())
_FALSE = frozenset('N n no No NO false False FALSE off Off OFF'.split())
_YAML_FLOATS = {**dict.fromkeys(('.nan', '.NaN', '.NAN'), math.nan),
                **dict.fromkeys(('.inf', '.Inf', '.INF', '+.inf', '+.Inf', '+.INF'), math.inf),
                **dict.fromkeys(('-.inf', '-.Inf', '-.INF'), -math.inf)}
_SPACE = r'[ \t\n\v\f\r]*'
_STRTOL = re.compile(_SPACE + r'([+-]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_STRTOD_DEC = re.compile(_SPACE + r'[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?')
_STRTOD_HEX = re.compile(_SPACE + r'[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                         r'([pP][+-]?\d+)?')
_STRTOD_WORD = re.compile(_SPACE + r'([+-]?)(inf|infinity|nan(\([0-9A-Za-z_]*\))?)',
                          re.IGNORECASE)
_STR_TAG = 'tag:yaml.org,2002:str'
_KINDS = {bool: 'booleans', int: 'integers', float: 'floats', str: 'strings'}
_NO_VALUE = object()


def _strtod(text: str) -> float | None:
    """C strtod of the whole text (None unless it takes all of it without ERANGE)."""
    if match := _STRTOD_WORD.fullmatch(text):
        sign, word = match.group(1, 2)
        return float(sign + ('nan' if word.lower().startswith('nan') else 'inf'))
    if _STRTOD_DEC.fullmatch(text):
        value, mantissa = float(text), re.split('[eE]', text)[0]
    elif _STRTOD_HEX.fullmatch(text):
        value, mantissa = float.fromhex(text.strip()), re.split('[pP]', text.strip()[2:])[0]
    else:
        return None
    nonzero = re.search('[1-9a-fA-F]' if _STRTOD_HEX.fullmatch(text) else '[1-9]', mantissa)
    if math.isinf(value) or (value == 0.0 and nonzero) or 0.0 < abs(value) < sys.float_info.min:
        return None                                   # ERANGE: overflow or underflow
    return value


def rcl_value(text: str, style: str | None = None, tag: str | None = None) -> Any:
    """A YAML scalar typed as rcl_yaml_param_parser types it (see the module doc); `style`
    None for plain, a quote for quoted, '|' or '>' for block scalars. _NO_VALUE for an
    empty plain scalar (rcl: "No value")."""
    if style is None and text == '':
        return _NO_VALUE
    if tag == _STR_TAG or style in ("'", '"'):
        return text
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    match = _STRTOL.fullmatch(text)
    if match:
        sign, body = match.groups()
        base = 16 if body[:2].lower() == '0x' else 8 if body.startswith('0') else 10
        value = int(sign + (body[2:] if base == 16 else body), base)
        if -2**63 <= value < 2**63:
            return value
    if text in _YAML_FLOATS:
        return _YAML_FLOATS[text]
    number = _strtod(text)
    return text if number is None else number


class _ParamFile:
    """Sections {name: {parameter: value}} and the line (1-based) of every parameter, from
    the YAML events of a parameter file, with rcl's rules (see the module doc)."""

    def __init__(self, path: Path, text: str) -> None:
        from ruamel.yaml import YAML
        self.path = path
        self.events = iter(list(YAML(typ='safe', pure=True).parse(text)))   # syntax first
        self.sections: dict[str, dict[str, Any]] = {}
        self.lines: dict[str, dict[str, int]] = {}

    def error(self, event: Any, text: str) -> ParamError:
        return ParamError(f'{self.path} line {event.start_mark.line + 1}: {text}')

    def read(self) -> _ParamFile:
        from ruamel.yaml.events import MappingStartEvent, NodeEvent
        for event in self.events:
            if isinstance(event, MappingStartEvent):
                self._names(())
            elif isinstance(event, NodeEvent):
                raise self.error(event, 'expected a mapping of node names (or "/**") to '
                                        '"ros__parameters"')
        return self

    def _key(self, event: Any, seen: dict[str, int]) -> str:
        from ruamel.yaml.events import ScalarEvent
        if not isinstance(event, ScalarEvent):
            raise self.error(event, 'a key must be a name, not a list, mapping or alias')
        if event.value in seen:
            raise self.error(event, f'duplicate key {event.value!r} (first at line '
                                    f'{seen[event.value]}): ROS 2 would silently keep only one '
                                    f'of the values; remove the other')
        seen[event.value] = event.start_mark.line + 1
        return event.value

    def _names(self, parts: tuple[str, ...]) -> None:
        from ruamel.yaml.events import MappingEndEvent, MappingStartEvent, SequenceStartEvent
        seen: dict[str, int] = {}
        while not isinstance(event := next(self.events), MappingEndEvent):
            key = self._key(event, seen)
            value = next(self.events)
            if not isinstance(value, MappingStartEvent):
                where = f'section {"/".join(parts)!r}: ' if parts else ''
                kind = 'a list' if isinstance(value, SequenceStartEvent) else 'a value'
                raise self.error(value, f'{where}{key!r} must hold "ros__parameters" or node '
                                        f'names (a mapping), not {kind}')
            if key != 'ros__parameters':
                self._names(parts + (key,))
            elif not parts:
                raise self.error(event, '"ros__parameters" needs a node name (or "/**") above')
            else:
                section = '/'.join(parts)
                self.sections.setdefault(section, {})
                self.lines.setdefault(section, {})
                self._params(section, '')

    def _params(self, section: str, prefix: str) -> int:
        """Read a mapping of parameters (names `prefix` + key); returns how many keys."""
        from ruamel.yaml.events import MappingEndEvent, MappingStartEvent, SequenceStartEvent
        seen: dict[str, int] = {}
        while not isinstance(event := next(self.events), MappingEndEvent):
            name = prefix + self._key(event, seen)
            value = next(self.events)
            if isinstance(value, MappingStartEvent):
                if self._params(section, name + '.'):
                    continue
                value = None                          # {}: not set, as rcl
            elif isinstance(value, SequenceStartEvent):
                value = self._list(section, name, event)
            else:
                value = self._scalar(section, name, value, event)
            if name in self.sections[section]:
                raise self.error(event, f'[{section}] parameter {name!r} is given twice (first '
                                        f'at line {self.lines[section][name]})')
            self.sections[section][name] = value
            self.lines[section][name] = event.start_mark.line + 1
        return len(seen)

    def _scalar(self, section: str, name: str, event: Any, key: Any) -> Any:
        from ruamel.yaml.events import ScalarEvent
        if not isinstance(event, ScalarEvent):
            raise self.error(event, f'[{section}] parameter {name!r}: aliases (*name) are not '
                                    f'supported by ROS 2')
        value = rcl_value(event.value, event.style, event.tag)
        if value is _NO_VALUE:
            raise self.error(key, f'[{section}] parameter {name!r} has no value')
        return value

    def _list(self, section: str, name: str, key: Any) -> list | None:
        from ruamel.yaml.events import CollectionStartEvent, SequenceEndEvent
        items = []
        while not isinstance(event := next(self.events), SequenceEndEvent):
            if isinstance(event, CollectionStartEvent):
                raise self.error(event, f'[{section}] parameter {name!r}: a list of lists or of '
                                        f'mappings is not a parameter (ROS 2 would flatten it)')
            items.append((self._scalar(section, name, event, key), event.value))
        kinds = {type(value) for value, _ in items}
        if kinds == {int, float}:
            whole = next(text for value, text in items if type(value) is int)
            raise self.error(key, f'[{section}] parameter {name!r}: a list mixing integers and '
                                  f'floats is refused by ROS 2: write {whole} as {whole}.0')
        if len(kinds) > 1:
            shown = ' and '.join(sorted(_KINDS[kind] for kind in kinds))
            raise self.error(key, f'[{section}] parameter {name!r}: a list mixing {shown} is '
                                  f'refused by ROS 2 (one type per list)')
        return [value for value, _ in items] or None    # []: not set, as rcl


def _decode(path: Path) -> str:
    """The text of a parameter file: UTF-8 (a BOM allowed) or UTF-16 with a BOM."""
    try:
        data = path.read_bytes()
    except OSError as error:
        raise ParamError(f'{path}: cannot read parameter file: {error.strerror}') from None
    utf16 = data.startswith((b'\xff\xfe', b'\xfe\xff'))
    try:
        return data.decode('utf-16' if utf16 else 'utf-8-sig')
    except UnicodeDecodeError as error:
        line = data[:error.start].count(b'\n') + 1
        raise ParamError(f'{path} line {line}: byte {error.start} (0x{data[error.start]:02x}) '
                         f'is not {"UTF-16" if utf16 else "UTF-8"}: ROS 2 reads parameter '
                         f'files as UTF-8; save the file as UTF-8') from None


def read_param_file(path: Path) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, int]]]:
    """({section: {parameter: value}}, {section: {parameter: line}}) of a ROS 2 parameter
    file, parsed as rcl parses it (see the module doc)."""
    from ruamel.yaml.error import YAMLError
    path = Path(path)
    text = _decode(path)
    try:
        parsed = _ParamFile(path, text).read()
    except YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(error, 'problem', None) or str(error).splitlines()[0]
        raise ParamError(f'{path}{where}: not valid YAML: {problem}') from None
    return parsed.sections, parsed.lines


def read_param_sections(path: Path) -> dict[str, dict[str, Any]]:
    """{section name: ros__parameters} of a ROS 2 parameter file (see `read_param_file`)."""
    return read_param_file(path)[0]


def load_params(path: Path | None) -> tuple[ReconstructionParams, dict[str, Any]]:
    """ReconstructionParams and node-only values from a ROS 2 parameter file (or defaults)."""
    if path is None:
        return ReconstructionParams(), {}
    sections, lines = read_param_file(Path(path))
    params = ReconstructionParams()
    node_values: dict[str, Any] = {}
    for name, values in sections.items():            # file order: the later value wins
        params, extra = params_from_mapping(values, f'{path} [{name}]', params, lines[name])
        node_values.update(extra)
    return params, node_values


def default_config_path(name: str = 'j2114_dolly.yaml') -> Path:
    """A config file shipped with the package (source tree or installed share dir)."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / 'config' / name, here.parents[1] / 'config' / name]
    try:  # installed with colcon / ament
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory('rollover_kinematics'))
        candidates.append(share / 'config' / name)
    except (ImportError, LookupError, ValueError, OSError):
        # ament_index is optional; LookupError: the package is not in the index;
        # OSError: AMENT_PREFIX_PATH unset (nothing sourced). Other errors are bugs.
        pass
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ParamError(f'config file {name!r} not found (looked in: '
                     f"{', '.join(str(c) for c in candidates)})")
