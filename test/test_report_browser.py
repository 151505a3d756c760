"""The report in a real browser: Debian's Chromium driven by playwright-core
(test/js/check-page.mjs) loads index.html of a `report` output served from 127.0.0.1.

Every image must load, no console error may appear (Chromium's own /favicon.ico 404
aside), and the summary table must be there. Skipped, with the reason, without node, the
npm packages (`make test` runs `npm ci` in test/js) or Chromium (`make test` installs
Debian's when run as root).
"""
from __future__ import annotations

import functools
import json
import os
import re
import shutil
import subprocess
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest


pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
JS = REPO / 'test' / 'js'
PARAMS = REPO / 'config' / 'j2114_dolly.yaml'
CHROMIUM = ('/usr/bin/chromium', '/usr/lib/chromium/chromium')


def _tools() -> tuple[str, str]:
    node = shutil.which('node')
    if node is None:
        pytest.skip('node is not installed (playwright-core needs Node.js >= 18)')
    if not (JS / 'node_modules' / 'playwright-core').is_dir():
        pytest.skip(f'npm packages missing in {JS}: run `make test` (it runs `npm ci` there)')
    chromium = os.environ.get('CHROMIUM_PATH') or next(
        (c for c in CHROMIUM if os.access(c, os.X_OK)), None)
    if chromium is None:
        pytest.skip('Chromium is not installed (`make test` installs Debian\'s chromium with '
                    'apt when run as root; or set CHROMIUM_PATH)')
    return node, chromium


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@pytest.fixture(scope='module')
def served(tmp_path_factory, sim_bag, rec_bag):
    """(report directory, its URL) of a report on a 1 s simulated rollover."""
    from rollover_kinematics.report import write_report
    base = tmp_path_factory.mktemp('report_browser')
    index = Path(write_report(rec_bag, base / 'report', truth_bag=sim_bag))
    handler = functools.partial(_Quiet, directory=str(index.parent))
    server = ThreadingHTTPServer(('127.0.0.1', 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield index.parent, f'http://127.0.0.1:{server.server_address[1]}'
    server.shutdown()
    server.server_close()


def _check(url: str, *args: str) -> tuple[subprocess.CompletedProcess, dict]:
    node, chromium = _tools()
    proc = subprocess.run([node, str(JS / 'check-page.mjs'), url, *args], cwd=JS,
                          capture_output=True, text=True, timeout=180,
                          env={**os.environ, 'CHROMIUM_PATH': chromium})
    lines = [x for x in proc.stdout.splitlines() if x.startswith('{')]
    assert lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc, json.loads(lines[-1])


def test_report_renders_in_chromium(served):
    """Every image loads, with its pixels; the summary and the impact table (the dolly's
    first impact, 0.55 s, in this 1 s record) are there; every figure has its caption."""
    directory, url = served
    proc, page = _check(f'{url}/index.html', '--table', 'table#summary',
                        '--count', 'table#impacts', '--count', 'table#impacts tr',
                        '--count', 'figure img', '--count', 'figcaption')
    assert proc.returncode == 0, proc.stderr[-3000:]
    figures = sorted(p.name for p in directory.glob('*.png'))
    print(f'\nChromium {page["browser"]}: {len(page["images"])} images, all loaded; '
          f'{page["tables"]} summary table; title {page["title"]!r}')
    assert page['problems'] == []
    assert sorted(i['src'] for i in page['images']) == figures and len(figures) >= 6
    assert all(i['complete'] and i['width'] > 100 and i['height'] > 100
               for i in page['images'])
    assert page['tables'] == 1 and page['title'].startswith('Rollover reconstruction report')
    assert re.search(r'Summary\s', page['text']) and 'Data quality' in page['text']
    counts = page['counts']
    assert counts['table#impacts'] == 1
    assert counts['table#impacts tr'] == 2                  # the header and one impact
    assert re.search(r'Impacts\s+peaks of \|specific force\| above 3 g', page['text'])
    assert re.search(r'impact\s+time \(s from the first sample[^)]*\)\)\s+peak '
                     r'\|specific force\| \(g\)\s+1\s+0\.5[45]\d\d\s+1\d\.\d\d', page['text'])
    assert counts['figure img'] == len(figures) == counts['figcaption']


def test_the_check_sees_a_missing_image_and_a_script_error(served, tmp_path):
    directory, url = served
    broken = directory / 'broken.html'
    figure = sorted(directory.glob('*.png'))[0].name
    broken.write_text(f'<!DOCTYPE html><html><head><title>broken</title></head><body>'
                      f'<img src="{figure}"><img src="missing.png">'
                      f'<script>console.error("boom")</script></body></html>')
    proc, page = _check(f'{url}/broken.html')
    assert proc.returncode == 1
    problems = '\n'.join(page['problems'])
    assert 'image not loaded: missing.png' in problems
    assert 'HTTP 404' in problems and 'console error: boom' in problems
    assert 'nothing matches table' in problems
    assert 'favicon' not in problems
