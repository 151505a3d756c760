"""Main-thread CPU timers for bench/breakdown.py (only when RK_BREAKDOWN_DIR is set).

Put on PYTHONPATH by bench/breakdown.py for the graph's processes. Wraps the functions of
`CATEGORIES` with time.thread_time_ns timers (inclusive time; a category's nested calls
are not counted twice), notes the process CPU (all threads) when the first sample is
taken or played and when the stream ends, and dumps JSON to
$RK_BREAKDOWN_DIR/<node>.<pid>.json at exit. About 0.3 us per wrapped call; only
batch-level functions are wrapped.
"""
import os

if os.environ.get('RK_BREAKDOWN_DIR'):
    import atexit
    import functools
    import importlib
    import importlib.util
    import json
    import sys
    import threading
    import time

    _clock = time.thread_time_ns
    _main = threading.main_thread().ident
    STATS: dict[str, list[int]] = {}          # category -> [calls, ns]
    MARKS: dict[str, float] = {}
    _active: list[str] = []

    # category: [(module, 'Class.method' or 'function'), ...]
    CATEGORIES = {
        'take input (rcl_take, the loop)': [
            ('rollover_kinematics.nodes.publishing', 'PolledSubscription.take')],
        'publish (rcl, rmw, Fast DDS)': [
            ('rollover_kinematics.nodes.publishing', 'Outbox.send'),
            ('rollover_kinematics.nodes.bag_player', 'BagPlayer._publish')],
        'decode CDR': [('rollover_kinematics.io.cdr', 'decode_imu')],
        'core (repair, conditioner, kinematics)': [
            ('rollover_kinematics.core.quality', 'StreamRepair.push'),
            ('rollover_kinematics.core.pipeline', 'Conditioner.push'),
            ('rollover_kinematics.core.pipeline', 'Conditioner.finish'),
            ('rollover_kinematics.core.pipeline', 'KinematicsStream.push'),
            ('rollover_kinematics.core.pipeline', 'KinematicsStream.finish')],
        'encode CDR': [('rollover_kinematics.io.outputs', 'chunk_topics'),
                       ('rollover_kinematics.nodes.imu_conditioner', '_encode')],
        'record (MCAP writer)': [('rollover_kinematics.io.recording', 'Recording.write'),
                                 ('rollover_kinematics.io.recording', 'Recording.close')],
        'flow control and progress': [
            ('rollover_kinematics.nodes.stream_node', 'StreamNode.report_progress'),
            ('rollover_kinematics.nodes.stream_node', 'StreamNode._on_progress'),
            ('rollover_kinematics.nodes.stream_node', 'StreamNode.max_in_flight_of')],
        'data-quality report': [
            ('rollover_kinematics.nodes.imu_conditioner', 'ImuConditioner._report_quality')],
        'bag reading': [('rollover_kinematics.nodes.bag_player', 'BagPlayer._next_block')],
        'stamp bookkeeping': [('rollover_kinematics.nodes.stream_stats', 'StreamStats.update'),
                              ('rollover_kinematics.nodes.stream_stats', 'header_stamps')],
        'node ticks (all, inclusive)': [
            ('rollover_kinematics.nodes.imu_conditioner', 'ImuConditioner._tick'),
            ('rollover_kinematics.nodes.kinematics_integrator', 'KinematicsIntegratorNode._tick'),
            ('rollover_kinematics.nodes.bag_player', 'BagPlayer._tick'),
            ('rollover_kinematics.nodes.bag_recorder', 'BagRecorder._tick')],
    }
    OUTER = 'node ticks (all, inclusive)'
    FIRST = {'decode CDR', 'publish (rcl, rmw, Fast DDS)', 'record (MCAP writer)'}
    END = [('rollover_kinematics.nodes.stream_node', 'StreamNode.end_stream'),
           ('rollover_kinematics.nodes.bag_player', 'BagPlayer._end'),
           ('rollover_kinematics.nodes.bag_recorder', 'BagRecorder._close_bag')]

    def _cpu() -> float:
        t = os.times()
        return t.user + t.system

    def timed(category: str, fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            if threading.get_ident() != _main or (category in _active and category != OUTER):
                return fn(*args, **kwargs)
            if category in FIRST:
                mark('first')        # the stream's first sample: start-up is over
            _active.append(category)
            t0 = _clock()
            try:
                return fn(*args, **kwargs)
            finally:
                _active.pop()
                s = STATS.setdefault(category, [0, 0])
                s[0] += 1
                s[1] += _clock() - t0
        return wrapper

    def ending(fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            mark('end')              # the stream's end: teardown from here
            return fn(*args, **kwargs)
        return wrapper

    _done: set[tuple[int, str]] = set()

    def _wrap(owner, attr: str, wrapper) -> None:
        if (id(owner), attr) not in _done and hasattr(owner, attr):
            _done.add((id(owner), attr))
            setattr(owner, attr, wrapper(getattr(owner, attr)))

    def _patch(module, name: str) -> None:
        """Wrap the targets of module `name` (dotted) that live in `module`."""
        for mod, target in END:
            if mod == name:
                owner_name, _, attr = target.rpartition('.')
                _wrap(getattr(module, owner_name, None), attr, ending)
        for category, targets in CATEGORIES.items():
            for mod, target in targets:
                if mod == name:
                    owner_name, _, attr = target.rpartition('.')
                    owner = getattr(module, owner_name, None) if owner_name else module
                    if owner is not None:
                        _wrap(owner, attr, lambda fn, c=category: timed(c, fn))

    def _patch_module(name: str) -> None:
        _patch(sys.modules[name], name)
        if name == 'rollover_kinematics.nodes.stream_node':
            # a node run as `python -m ...` is __main__, which no finder sees: patch its
            # module when the node starts its timer (and take the patched tick)
            stream_node = sys.modules[name]
            start = stream_node.StreamNode.start_timer

            def start_timer(self, period_s, callback, _start=start):
                module = sys.modules[type(self).__module__]
                if module.__name__ == '__main__':
                    spec = getattr(module, '__spec__', None)
                    _patch(module, spec.name if spec else '')
                    callback = getattr(self, getattr(callback, '__name__', ''), callback)
                return _start(self, period_s, callback)
            stream_node.StreamNode.start_timer = start_timer

    class _Finder:
        """Patch the modules of CATEGORIES once they are imported."""

        wanted = {mod for targets in CATEGORIES.values() for mod, _ in targets} | \
            {mod for mod, _ in END}

        def find_spec(self, name, path=None, target=None):
            if name not in self.wanted:
                return None
            self.wanted.discard(name)
            spec = importlib.util.find_spec(name)
            loader = spec.loader
            exec_module = loader.exec_module

            def patched(module, _exec=exec_module, _name=name):
                _exec(module)
                _patch_module(_name)
            loader.exec_module = patched
            return spec

    sys.meta_path.insert(0, _Finder())

    def mark(name: str) -> None:
        if name not in MARKS:
            MARKS[name] = _cpu()
            MARKS[name + '_wall'] = time.time()

    def _dump() -> None:
        MARKS['exit'] = _cpu()
        main = sys.modules.get('__main__')
        name = getattr(main, 'NAME', None) or os.path.basename(sys.argv[0])
        out = {'stats': {k: {'calls': v[0], 'cpu_s': v[1] / 1e9} for k, v in STATS.items()},
               'marks': MARKS}
        path = os.path.join(os.environ['RK_BREAKDOWN_DIR'], f'{name}.{os.getpid()}.json')
        with open(path, 'w') as file:
            json.dump(out, file, indent=1)
    atexit.register(_dump)
