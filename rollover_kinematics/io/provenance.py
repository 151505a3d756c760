"""The provenance record of the bags the package writes (`import`, `reconstruct`, `run`).

One MCAP Metadata record named `rollover_kinematics` (METADATA_NAME) in the bag's .mcap,
listed in its summary's metadata index. MCAP Metadata maps strings to strings; the
structured values are JSON or YAML text, as said per key:

    format             'rollover_kinematics provenance 1' (this layout)
    version            the package version (rollover_kinematics.__version__)
    written_by         'import' | 'reconstruct' | 'run'
    command            JSON array: the command line, program name first
    parameters         YAML text. reconstruct, run: a ROS 2 parameter file of every
                       reconstruction parameter (core/params.py), defaults included, resolved
                       (file, then command-line flags such as --allow-stuck): io/params.
                       load_params reads it back to the same ReconstructionParams. Empty
                       lists are written as comments (ROS 2 reads [] as "not set"; every
                       empty value is its default). import: its resolved options (the
                       fields of io/importer's option records, one per flag)
    parameters_format  'ros2_params' | 'import_options': which of the two `parameters` is
    source             JSON: {"path": the input as given, "files": [{"path", "sha256",
                       "bytes"}]}: for a bag directory its .mcap file(s), for import the
                       files read (ISO-MME: .mme, .chn and channel files)
    import             JSON: the import's description (io/import_report.describe: source
                       files, channel codes/columns, units, axes conversion, T0,
                       resampling, output); an imported bag's, carried over unchanged by
                       reconstruct and run from their input bag
    t0_stamp_ns        decimal integer: the header stamp of the test's time zero T0 (the
                       import's --stamp-base); carried over from the input bag
    t0_stamp           the same as ISO 8601 UTC text
    log_time           run only: how the recorder set the log times ('header': the
                       header stamps, as run replays; 'receive': the time received)

`import`, `t0_stamp_ns` and `t0_stamp` are absent when the input bag has no T0 (a simulated
bag, a bag of another tool). `read_provenance` reads the record back; `params_of`,
`t0_stamp_ns` and `summary_lines` interpret it for the export headers and the report.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rollover_kinematics import __version__
from rollover_kinematics.core.params import PARAM_NAMES, ReconstructionParams
from rollover_kinematics.errors import BagError, ParamError
from rollover_kinematics.io.import_report import sha256_of
from rollover_kinematics.io.import_time import utc_text

__all__ = ['FORMAT', 'METADATA_NAME', 'TimeBase', 'add_to_bag', 'bag_record', 'header_lines',
           'import_record', 'params_of', 'params_yaml', 'read_provenance', 'set_command',
           'source_record', 'summary_lines', 't0_stamp_ns', 'time_base']

METADATA_NAME = 'rollover_kinematics'
FORMAT = 'rollover_kinematics provenance 1'
CARRIED = ('import', 't0_stamp_ns', 't0_stamp')      # from the input bag's record
_COMMAND: list[str] = []


def set_command(argv: Sequence[str]) -> None:
    """The command line to record (commands/main.py sets it; else sys.argv is used)."""
    _COMMAND[:] = [str(a) for a in argv]


def command() -> list[str]:
    """The command line of this process: as set, else sys.argv (program name only)."""
    if _COMMAND:
        return list(_COMMAND)
    return [Path(sys.argv[0]).name or 'python', *sys.argv[1:]]


# --------------------------------------------------------------------------- parameters
def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float)):
        return repr(float(value))                 # always a float to rcl: 60.0, 1e-05
    return "'" + str(value).replace("'", "''") + "'"   # quoted: a string to rcl


def params_yaml(params: ReconstructionParams, header: Sequence[str] = ()) -> str:
    """Every reconstruction parameter as a ROS 2 parameter file (module doc)."""
    defaults = ReconstructionParams()
    lines = [f'# {line}' for line in header] + ['/**:', '  ros__parameters:']
    for name in PARAM_NAMES:
        value = getattr(params, name)
        if isinstance(value, tuple):
            if not value:
                if getattr(defaults, name) != ():
                    raise ParamError(f'{name}: an empty list that is not the default')
                lines.append(f'    # {name}: []   (empty: the default; ROS 2 reads [] as not '
                             f'set)')
                continue
            text = '[' + ', '.join(_scalar(v) for v in value) + ']'
        else:
            text = _scalar(value)
        lines.append(f'    {name}: {text}')
    return '\n'.join(lines) + '\n'


def params_of(record: dict[str, str] | None, where: str = 'provenance record'
              ) -> ReconstructionParams | None:
    """The ReconstructionParams of a record (None without reconstruction parameters): its
    `parameters` text read as a parameter file by io/params.load_params (errors name
    `where`)."""
    from rollover_kinematics.io.params import load_params

    if not record or record.get('parameters_format') != 'ros2_params':
        return None
    fd, name = tempfile.mkstemp(prefix='provenance-', suffix='.yaml')
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as file:
            file.write(record.get('parameters', ''))
        return load_params(Path(name))[0]
    except ParamError as error:
        raise ParamError(str(error).replace(name, f'{where}: parameters')) from None
    finally:
        os.unlink(name)


# --------------------------------------------------------------------------- records
def source_record(path: Path | str, files: Sequence[dict[str, Any]] | None = None) -> str:
    """JSON text of the input: its path and, for each file (a bag directory: its .mcap
    files), path, SHA-256 and size; `files` given when known already (import)."""
    path = Path(path)
    if files is None:
        found = [path] if path.is_file() else sorted(path.glob('*.mcap'))
        files = []
        for item in found:
            digest, size = sha256_of(item)
            files.append({'path': str(item), 'sha256': digest, 'bytes': size})
    return json.dumps({'path': str(path), 'resolved': str(path.resolve()), 'files': list(files)})


def _record(written_by: str, parameters: str, parameters_format: str, source: str,
            carried: dict[str, str]) -> dict[str, str]:
    return {'format': FORMAT, 'version': __version__, 'written_by': written_by,
            'command': json.dumps(command()), 'parameters': parameters,
            'parameters_format': parameters_format, 'source': source, **carried}


def bag_record(written_by: str, params: ReconstructionParams, source: Path | str,
               input_record: dict[str, str] | None = None) -> dict[str, str]:
    """The record of a reconstruction bag (`reconstruct`, `run`) from input bag `source`
    (whose own record, `input_record`, gives `import` and T0)."""
    carried = {key: input_record[key] for key in CARRIED if input_record and key in input_record}
    header = [f'rollover_kinematics {__version__} {written_by}: the resolved reconstruction '
              f'parameters (every key, defaults included)']
    return _record(written_by, params_yaml(params, header), 'ros2_params',
                   source_record(source), carried)


def import_record(description: dict[str, Any], options: Sequence[Any],
                  sources: Sequence[Path | str]) -> dict[str, str]:
    """The record of an imported bag: `description` (ImportResult.description), the option
    records used (dataclasses), the sources as given."""
    import dataclasses

    from rollover_kinematics.io.mcap_writer import yaml_dump

    files = [{'path': description[f'source.{k}.path'],
              'sha256': description[f'source.{k}.sha256'],
              'bytes': description[f'source.{k}.bytes']}
             for k in range(1, int(description.get('sources', 0)) + 1)]
    resolved = {type(record).__name__: dataclasses.asdict(record) for record in options}
    stamp = int(description['t0_stamp_ns'])
    source = json.dumps({'path': ', '.join(map(str, sources)),
                         'resolved': ', '.join(str(Path(s).resolve()) for s in sources),
                         'files': files})
    return _record('import', yaml_dump(resolved), 'import_options', source,
                   {'import': json.dumps(description), 't0_stamp_ns': str(stamp),
                    't0_stamp': utc_text(stamp)})


# --------------------------------------------------------------------------- bags
def read_provenance(bag: Path | str) -> dict[str, str] | None:
    """The bag's `rollover_kinematics` record, None when it has none (or is no single-file
    MCAP bag, e.g. sqlite3). BagError when the file cannot be read."""
    from rollover_kinematics.io.bag_source import bag_path, single_mcap
    from rollover_kinematics.io.mcap_metadata import read_metadata

    if single_mcap(bag_path(bag)) is None:
        return None
    record = read_metadata(bag).get(METADATA_NAME)
    t0_stamp_ns(record, f'{bag}: its provenance record')          # checked here
    return record


def add_to_bag(bag: Path | str, written_by: str, source: Path | str,
               params_file: Path | str | None) -> Path:
    """Append the record of a finished reconstruction bag (`run`: the recorder's bag) with
    the parameters of `params_file` and the T0 of input bag `source`."""
    from rollover_kinematics.io.mcap_metadata import append_metadata
    from rollover_kinematics.io.params import load_params

    params = load_params(Path(params_file) if params_file else None)[0]
    record = bag_record(written_by, params, source, read_provenance(source))
    log_time = recorded_log_time(Path(bag))
    if log_time:
        record['log_time'] = log_time      # how the recorder set the log times
    return append_metadata(bag, METADATA_NAME, record)


def recorded_log_time(bag: Path) -> str | None:
    """The log-time rule a recorder wrote in metadata.yaml's custom_data ('header' or
    'receive', io/recording.py), None when it says none."""
    from ruamel.yaml import YAML
    try:
        info = YAML(typ='safe').load((bag / 'metadata.yaml').read_text('utf8')) or {}
        custom = info['rosbag2_bagfile_information'].get('custom_data') or {}
    except (OSError, KeyError, AttributeError, TypeError):
        return None
    value = custom.get('log_time') if isinstance(custom, dict) else None
    return str(value) if value else None


def t0_stamp_ns(record: dict[str, str] | None, where: str = 'provenance record'
                ) -> int | None:
    """The header stamp of T0 (ns) when the record knows it (BagError naming `where` if it
    is no integer of ns)."""
    if not record or 't0_stamp_ns' not in record:
        return None
    text = record['t0_stamp_ns']
    if not text.strip().lstrip('-').isdigit():
        raise BagError(f'{where}: t0_stamp_ns {text!r} is not an integer number of ns')
    return int(text)


def summary_lines(record: dict[str, str] | None) -> list[str]:
    """The record in a few lines (export headers, the report): version, command, source,
    T0, the import's sources; the parameters are given in full by the callers."""
    if not record:
        return ['provenance: none recorded in the bag (no rollover_kinematics Metadata '
                'record: an older version or another tool wrote it)']
    lines = [f"written by: rollover_kinematics {record.get('version', '?')} "
             f"{record.get('written_by', '?')}",
             f"command: {' '.join(json.loads(record.get('command', '[]')))}"]
    source = json.loads(record.get('source', '{}'))
    lines.append(f"input: {source.get('path', '?')}")
    lines += [f"  {item['path']}: sha256 {item['sha256']}, {item['bytes']} bytes"
              for item in source.get('files', [])]
    stamp = t0_stamp_ns(record)
    lines.append(f'T0 (test time zero): header stamp {stamp} ns = {utc_text(stamp)}'
                 if stamp is not None else 'T0: not known (no import record in the input)')
    if 'import' in record:
        description = json.loads(record['import'])
        files = [description[f'source.{k}.path'] for k in
                 range(1, int(description.get('sources', 0)) + 1)]
        lines.append(f"imported from ({description.get('format', '?')}, axes "
                     f"{description.get('axes', '?')}: {description.get('axes.mapping', '')}): "
                     + ', '.join(files))
    if 'log_time' in record:
        lines.append(f"log time: {record['log_time']} (the recorder's rule)")
    return lines


def header_lines(record: dict[str, str] | None) -> list[str]:
    """`summary_lines` and the parameters as recorded (export headers)."""
    lines = summary_lines(record)
    if record and 'parameters' in record:
        kind = ('a ROS 2 parameter file: every reconstruction parameter, resolved'
                if record.get('parameters_format') == 'ros2_params' else 'the import options')
        lines.append(f'parameters ({kind}):')
        lines += [f'  {line}' for line in record['parameters'].splitlines()
                  if line.strip() and not line.startswith('#')]
    return lines


class TimeBase(NamedTuple):
    """What the time of exports and report figures counts from."""

    origin_ns: int       # T0's header stamp, else the first sample's
    from_t0: bool
    label: str           # 's from T0 (2026-01-01T00:00:00Z)' or 's from the first sample (...)'
    text: str            # one line for a header

    def seconds(self, stamps_ns: np.ndarray) -> np.ndarray:
        """(stamps - origin) / 1e9: an exact integer difference, one rounded division."""
        return (np.asarray(stamps_ns, dtype=np.int64) - np.int64(self.origin_ns)) / 1e9


def time_base(stamps_ns: np.ndarray, record: dict[str, str] | None) -> TimeBase:
    """From T0 when the record knows it (an imported test), else from the first sample."""
    t0 = t0_stamp_ns(record)
    if t0 is not None:
        label = f's from T0 ({utc_text(t0)})'
        return TimeBase(t0, True, label, f"{label}: the test's time zero (header stamp {t0} "
                        f'ns, from the import); samples before T0 (pre-trigger) are negative')
    first = int(stamps_ns[0])
    label = f's from the first sample ({utc_text(first)})'
    return TimeBase(first, False, label, f'{label}: the bag records no T0 (not an imported '
                    f'test, or written without a provenance record); header stamp {first} ns')
