"""`run_main`: the entry point every node shares (--help, rclpy init, spin, clean exit).

Exit status: 0 done (or stopped by SIGINT/SIGTERM), 1 crashed (a traceback) or lost
samples / reported a problem, 2 bad input: cannot start (a RolloverError: bad parameter,
missing file; rclpy's ParameterException: a parameter of the wrong type; a parameter file
that rcl or io.params refuses), refused its data (StreamNode.refuse), or a RolloverError
raised while spinning (a damaged chunk met mid-stream: its exit_status, no traceback).
A non-zero status ends with one line `<prog>: error: <reason>` on stderr (`run` reports
that line). Once the nodes are closed (their output complete) the way out is bounded:
a teardown stuck for EXIT_GUARD_S is reported with every thread's stack and the process
exits with its status all the same, or with 1 after EXIT_DUMP_S if the stuck call holds
the GIL (`_guard_exit`).

Started by `run` (PARENT_PID_VAR set), a node stops as on SIGTERM when `run` is gone:
the kernel sends it SIGTERM (prctl PR_SET_PDEATHSIG), and the spin loop checks its parent
pid as well; the recorder then moves its bag to where `run` would have (ORPHAN_MOVE_VAR),
so that a SIGKILLed `run` leaves `OUT.incomplete`, not a bag hidden in its staging folder.
"""
from __future__ import annotations

import itertools
import json
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from rollover_kinematics.errors import RolloverError
from rollover_kinematics.nodes.node_params import Param, help_text, with_common

PARENT_PID_VAR = 'ROLLOVER_KINEMATICS_PARENT_PID'     # as graph/runner.py sets them
ORPHAN_MOVE_VAR = 'ROLLOVER_KINEMATICS_ORPHAN_MOVE'
PR_SET_PDEATHSIG = 1


def expected_parent() -> int | None:
    """The pid of the `run` that started this node (None when started by hand)."""
    try:
        return int(os.environ[PARENT_PID_VAR])
    except (KeyError, ValueError):
        return None


def orphaned() -> bool:
    """True when `run` started this node and is gone (the node was re-parented)."""
    parent = expected_parent()
    return parent is not None and os.getppid() != parent


def die_with_parent() -> None:
    """Ask the kernel for SIGTERM when the parent dies (Linux; elsewhere the spin loop's
    check of the parent pid does it)."""
    if expected_parent() is None:
        return
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def move_orphaned_output() -> None:
    """`run` died: its recorder moves the bag it closed to OUT.incomplete (and removes the
    staging folder if nothing else is left in it)."""
    spec = os.environ.get(ORPHAN_MOVE_VAR)
    if not spec or not orphaned():
        return
    try:
        recorded, aside, staging = (Path(p) for p in json.loads(spec))
    except (ValueError, TypeError):
        return
    if not (recorded / 'metadata.yaml').is_file():
        return
    import shutil
    if aside.exists():
        shutil.rmtree(aside, ignore_errors=True)
    try:
        recorded.rename(aside)
        staging.rmdir()
    except OSError:
        return
    try:                    # run's pipe may be gone: the note is all that can fail here
        print(f'[WARN] run is gone: incomplete output moved to {aside}', file=sys.stderr,
              flush=True)
    except OSError:
        pass


def _detach_output() -> None:
    """`run` is gone, and with it the reading end of this node's stdout/stderr: write
    them to /dev/null from now on (else the first line logged on the way out raises
    BrokenPipeError and the clean-up stops there)."""
    try:
        sys.stdout.flush()
    except OSError:
        pass
    devnull = os.open(os.devnull, os.O_WRONLY)
    for fd in (1, 2):
        os.dup2(devnull, fd)
    os.close(devnull)


def check_param_files(argv: Sequence[str]) -> None:
    """The --params-file files among the ROS arguments, read as rcl reads them
    (io/params.py: ParamError naming the file, line and key; duplicate keys too)."""
    from rollover_kinematics.errors import ParamError
    from rollover_kinematics.io.params import read_param_file
    args = list(argv)
    if '--ros-args' not in args:
        return
    ros = args[args.index('--ros-args') + 1:]
    for flag, value in itertools.pairwise(ros):
        if flag == '--params-file':
            path = Path(value)
            if not path.is_file():
                raise ParamError(f'{path}: parameter file does not exist')
            read_param_file(path)


def _user_args(argv: Sequence[str]) -> list[str]:
    args = list(argv[1:])
    return args[:args.index('--ros-args')] if '--ros-args' in args else args


def _command_line(prog: str, description: str, specs: Sequence[Param],
                  argv: Sequence[str]) -> int | None:
    """--help (0) or arguments before --ros-args (2); None to go on."""
    user = _user_args(argv)
    if '-h' in user or '--help' in user:
        print(help_text(prog, description, with_common(specs)))
        return 0
    if user:
        print(f'{prog}: error: unexpected arguments {user} (parameters go after --ros-args)',
              file=sys.stderr)
        return 2
    return None


def _spin(prog: str, nodes: list, stopped: list[int], keep: list,
          failures: list[tuple[int, str]]) -> int:
    """Spin `nodes` until all are done, or SIGINT/SIGTERM; 1 if a callback crashed, the
    error's exit status (2: bad input) if it raised a RolloverError (e.g. a damaged chunk
    of the bag being played), its one line put in `failures`, no traceback. The
    executor is put in `keep`: the caller drops it only after the nodes are destroyed
    (an EventsExecutor destroyed while its nodes' callbacks are registered aborts the
    process: "Destroying callback manager with callbacks remaining")."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    code = 0
    executor = None
    try:
        executor = EventsExecutor()
        keep.append(executor)
        for node in nodes:
            executor.add_node(node)
        while rclpy.ok() and not stopped and not all(node.done for node in nodes):
            executor.spin_once(timeout_sec=0.1)
            for node in nodes:          # a stalled tick timer (StreamNode.watchdog)
                watchdog = getattr(node, 'watchdog', None)
                if watchdog is not None and not node.done:
                    watchdog()
            if orphaned():              # `run` is gone (and PDEATHSIG did not come)
                _detach_output()        # its pipe is gone: a print would raise EPIPE
                print(f'[WARN] {prog}: its parent (run) is gone: stopping', file=sys.stderr,
                      flush=True)
                stopped.append(int(signal.SIGTERM))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RolloverError as error:      # bad input met while spinning: one line, no traceback
        if not stopped and rclpy.ok():
            code = error.exit_status
            failures.append((code, str(error)))
    except Exception:  # noqa: BLE001
        if not stopped and rclpy.ok():   # else: SIGINT/SIGTERM while starting or spinning
            traceback.print_exc()
            print(f'{prog}: error: crashed (see traceback above)', file=sys.stderr)
            code = 1
    try:
        if executor is not None:
            executor.shutdown()
    except Exception:  # noqa: BLE001, S110 - on the way out: nothing left to do about it
        pass
    return code


def _close(prog: str, nodes: list, code: int,
           failures: Sequence[tuple[int, str]] = ()) -> int:
    """Close (summary, trace, recording) and destroy `nodes`; the worst exit code among
    them and `code`. A non-zero status ends with one line: the RolloverError that ended
    the spin (`failures`), else the node's reason (`reason`). Once they are closed the
    output is complete: it goes where `run` says (if `run` is gone) and the rest of the
    way out is guarded (`_guard_exit`)."""
    reasons = list(failures)
    for node in reversed(nodes):
        try:
            node.close()
        except Exception:  # noqa: BLE001
            traceback.print_exc()
            code = max(code, 1)
        code = max(code, node.exit_code)
        reason = getattr(node, 'reason', lambda: None)()
        if node.exit_code and reason:
            reasons.append((node.exit_code, reason))
    line = None
    if reasons:                  # bad input first, then the first node's reason
        worst = max(status for status, _ in reasons)
        text = next(reason for status, reason in reasons if status == worst)
        line = f'{prog}: error: {text}'
    move_orphaned_output()
    if line is not None:         # before the teardown: one stuck holding the GIL prints nothing
        print(line, file=sys.stderr, flush=True)
    if nodes:
        _guard_exit(prog, code, line)
    for node in nodes:
        try:
            node.destroy_node()
        except Exception:  # noqa: BLE001, S110 - on the way out: nothing left to do about it
            pass
    return code


EXIT_GUARD_S = 5.0       # the teardown after the nodes' close (DDS entities, rclpy, exit)
EXIT_DUMP_S = 15.0       # ... stuck with the GIL held: tracebacks, exit status 1


def _guard_exit(prog: str, code: int, line: str | None) -> None:
    """Bound the way out once the nodes are closed. The middleware's teardown (destroying
    the DDS entities, rclpy's shutdown, the interpreter's exit) has hung in a loaded test
    suite: a finished imu_pipeline, its summaries printed, did not exit for 18 s until
    `run` killed it (and a SIGKILLed run's recorder did not move its bag). After
    EXIT_GUARD_S a daemon thread prints where the process is stuck (every thread's
    stack), then `line` again (the node's one-line reason stays the last line), and ends
    the process with `code`. rclpy's destroy_node holds the GIL through the DDS teardown
    (the participant goes with the last node), so a hang there keeps that thread from
    running: then faulthandler prints the stacks after EXIT_DUMP_S and exits with 1
    (`line` was printed before the teardown). Neither covers the C++ destructors after
    the interpreter's own shutdown. A process ended this way leaves its Fast DDS
    segments in /dev/shm: `run` removes those nobody uses (graph/runner.py)."""
    import faulthandler
    import threading

    def guard() -> None:
        time.sleep(EXIT_GUARD_S)
        try:
            print(f'[WARN] {prog}: stuck for {EXIT_GUARD_S:g} s on the way out, after its '
                  f'output was complete: exiting with status {code}; where it was:',
                  file=sys.stderr, flush=True)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
            if line is not None:
                print(line, file=sys.stderr, flush=True)
            sys.stdout.flush()
        except (OSError, ValueError):  # run's pipe gone: nothing to tell it
            pass
        move_orphaned_output()     # `run` may have died since
        os._exit(code)

    threading.Thread(target=guard, name='exit-guard', daemon=True).start()
    try:
        faulthandler.dump_traceback_later(EXIT_DUMP_S, exit=True, file=sys.stderr)
    except (OSError, ValueError, RuntimeError):  # no usable stderr (detached): no dump
        pass


def run_main(prog: str, description: str, specs: Sequence[Param],
             factory: Callable[[], list], argv: Sequence[str] | None = None) -> int:
    """Entry point shared by the nodes: build the nodes with `factory` (after rclpy.init),
    spin them until they are done, close them; the exit status (module docstring)."""
    argv = list(sys.argv if argv is None else argv)
    code = _command_line(prog, description, specs, argv)
    if code is not None:
        return code
    import rclpy
    from rclpy.exceptions import ParameterException

    stopped: list[int] = []

    def on_signal(signum, frame):   # rclpy's handler shuts the context down, then calls this
        stopped.append(signum)

    die_with_parent()
    if orphaned():                  # `run` died before this node got going
        return 0
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        check_param_files(argv)     # rcl's own refusal would be an RCLError traceback
        rclpy.init(args=argv)
    except RolloverError as error:
        print(f'{prog}: error: {error}', file=sys.stderr)
        return 2
    except Exception as error:
        if type(error).__name__ != 'RCLError':
            raise
        print(f'{prog}: error: cannot start ROS with these arguments: '
              f'{str(error).splitlines()[0]}', file=sys.stderr)
        return 2
    nodes: list = []
    executors: list = []
    failures: list[tuple[int, str]] = []
    code = 0
    try:
        try:
            nodes = factory()
        except (RolloverError, ParameterException) as error:   # bad parameter, file, data
            if stopped:             # interrupted while starting: nothing to finish
                return 0
            print(f'{prog}: error: {error}', file=sys.stderr)
            return 2
        except Exception:
            if stopped or not rclpy.ok():   # SIGINT/SIGTERM while the nodes were built
                return 0
            raise
        code = _spin(prog, nodes, stopped, executors, failures)
    finally:
        _quiet_signals(on_signal)   # on the way out: a late SIGINT must not change the code
        if orphaned():
            _detach_output()
        try:
            code = _close(prog, nodes, code, failures)
            rclpy.try_shutdown()
            _never_destroy(executors)   # now that the nodes are destroyed
            _quiet_signals(on_signal)   # rclpy's shutdown restores the handlers it replaced
        finally:                        # whatever failed above: the bag goes where run says
            move_orphaned_output()
    return code


def _never_destroy(executors: list) -> None:
    """Keep the executors alive to the end of the process. rclpy's EventsExecutor aborts
    the process in its destructor when its callback manager still holds a callback
    ("Destroying callback manager with callbacks remaining", SIGABRT), which now and then
    happens after a SIGTERM under load even with the nodes destroyed first (1 run in
    about 20 of a bare recorder stopped by SIGTERM while the test suite ran beside it):
    a finished run, its bag complete, then exited -6. Its memory goes with the process."""
    import ctypes
    for executor in executors:
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(executor))
    executors.clear()


def _quiet_signals(handler) -> None:
    """SIGINT/SIGTERM only noted from here on (no KeyboardInterrupt, no default exit)."""
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
