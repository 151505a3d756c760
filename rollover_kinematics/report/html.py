"""index.html of a report: warnings, summary table, detected impacts, provenance and
parameters, data-quality flags, the figures."""
from __future__ import annotations

from collections.abc import Sequence
from html import escape
from typing import NamedTuple


class QualityStatus(NamedTuple):
    level: str          # OK, WARN, ERROR, STALE
    name: str
    message: str
    values: tuple[tuple[str, str], ...]


class Figure(NamedTuple):
    file: str
    caption: str


class ImpactTable(NamedTuple):
    """The detected impacts: the rule, the time axis and (number, time s, peak g) rows."""

    rule: str
    time_label: str
    rows: Sequence[tuple[str, str, str]]


def _impacts(table: ImpactTable | None) -> list[str]:
    if table is None:
        return []
    out = ['<h2>Impacts</h2>', f'<p>{escape(table.rule)}.</p>']
    if not table.rows:
        return out + ['<p id="no-impacts">No impact detected.</p>']
    out.append(f'<table id="impacts"><tr><th>impact</th><th>{escape(table.time_label)}</th>'
               '<th>peak |specific force| (g)</th></tr>')
    out += [f'<tr><td class="num">{escape(n)}</td><td class="num">{escape(t)}</td>'
            f'<td class="num">{escape(g)}</td></tr>' for n, t, g in table.rows]
    return out + ['</table>']


_STYLE = """
body { font-family: sans-serif; margin: 1.5em; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em 0; }
td, th { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #eee; }
td.num { text-align: right; font-family: monospace; }
.OK { background: #dff0d8; } .WARN { background: #fcf8e3; } .ERROR { background: #f2dede; }
.STALE { background: #eee; }
figure { margin: 1em 0 2em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; }
"""


def _table(name: str, rows: Sequence[tuple[str, str]]) -> list[str]:
    return ([f'<table id="{name}">'] + [f'<tr><th>{escape(k)}</th><td class="num">{escape(v)}'
                                         f'</td></tr>' for k, v in rows] + ['</table>'])


def _warnings(quality: Sequence[QualityStatus] | None) -> list[str]:
    """The WARN and ERROR statuses first, one item each, so that none is missed."""
    flagged = [st for st in quality or () if st.level in ('WARN', 'ERROR')]
    if not flagged:
        return []
    return (['<h2>Warnings</h2>', '<ul id="warnings">']
            + [f'<li class="{escape(st.level)}">{escape(st.level)}: {escape(st.name)}: '
               f'{escape(st.message)}</li>' for st in flagged] + ['</ul>'])


def render_index(title: str, summary: Sequence[tuple[str, str]],
                 quality: Sequence[QualityStatus] | None, figures: Sequence[Figure],
                 notes: Sequence[str] = (), provenance: Sequence[tuple[str, str]] = (),
                 parameters: Sequence[tuple[str, str]] = (),
                 impacts: ImpactTable | None = None) -> str:
    """The page: warnings, summary table, the impacts, provenance and parameters,
    data-quality table, then each figure (linked and embedded)."""
    out = ['<!DOCTYPE html>', '<html lang="en"><head><meta charset="utf-8">',
           f'<title>{escape(title)}</title><style>{_STYLE}</style></head><body>',
           f'<h1>{escape(title)}</h1>', *_warnings(quality), '<h2>Summary</h2>',
           *_table('summary', summary), *_impacts(impacts)]
    if provenance:
        out += ['<h2>Provenance (the bag\'s rollover_kinematics record)</h2>',
                *_table('provenance', provenance)]
    if parameters:
        out += ['<h2>Parameters (as recorded, every key)</h2>', *_table('parameters', parameters)]
    out.append('<h2>Data quality (/rollover/data_quality)</h2>')
    if quality is None:
        out.append('<p>The bag has no /rollover/data_quality topic.</p>')
    else:
        out.append('<table id="quality"><tr><th>level</th><th>status</th><th>message</th>'
                   '<th>values</th></tr>')
        for st in quality:
            values = '<br>'.join(f'{escape(k)} = {escape(v)}' for k, v in st.values)
            out.append(f'<tr class="{escape(st.level)}"><td>{escape(st.level)}</td>'
                       f'<td>{escape(st.name)}</td><td>{escape(st.message)}</td>'
                       f'<td>{values}</td></tr>')
        out.append('</table>')
    if notes:
        out.append('<ul>' + ''.join(f'<li>{escape(n)}</li>' for n in notes) + '</ul>')
    out.append('<h2>Figures</h2><ul>')
    out += [f'<li><a href="{escape(f.file)}">{escape(f.file)}</a>: {escape(f.caption)}</li>'
            for f in figures]
    out.append('</ul>')
    for f in figures:
        out.append(f'<figure id="{escape(f.file)}"><a href="{escape(f.file)}">'
                   f'<img src="{escape(f.file)}" alt="{escape(f.caption)}"></a>'
                   f'<figcaption>{escape(f.file)}: {escape(f.caption)}</figcaption></figure>')
    out.append('</body></html>')
    return '\n'.join(out) + '\n'
