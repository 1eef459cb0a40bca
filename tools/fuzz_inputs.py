"""Mutate every field of every bundled mission and vehicle preset and run each mutant through
the real command line: ``quad-offboard check`` and ``fly`` up to the point where it would open
a socket (``offboard.cli.fly.prepare``).

    .venv/bin/python tools/fuzz_inputs.py [--mutations 1000] [--seed 0] [--timeout 10] [--show 5]

Every mutant must either load (``check`` exits 0 and ``fly`` prepares it) or be refused with
exit 2 and one line naming the file and the key (or the timeline piece) that is wrong, by
``check`` and by ``fly``'s input stage with the same message, before anything is armed. Prints
the counts: loaded, refused, tracebacks, hangs (a mutant that takes longer than ``--timeout`` seconds), and mutants that
were refused with a message that is not one line naming the key.

The mutation engine (``field_paths``, ``mutations``, ``run_mutant``) is also what
``tests/test_input_fuzz.py`` drives with hypothesis.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import math
import re
import signal
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from offboard.missions.loader import BUNDLED_DIR, bundled_mission_names  # noqa: E402
from offboard.missions.schema import (  # noqa: E402
    CircleSegment,
    Figure8Segment,
    Geofence,
    HoverSegment,
    Land,
    Limits,
    MissionSpec,
    StepSegment,
    WaypointsSegment,
)
from offboard.model.params import (  # noqa: E402
    PRESET_DIR,
    LinearThrust,
    QuadraticThrust,
    Rotor,
    VehicleParams,
    preset_names,
)

# The mission a mutated vehicle file is checked with: the most demanding bundled one.
VEHICLE_TEST_MISSION = "figure8"


@dataclass(frozen=True)
class Source:
    kind: str  # "mission" or "vehicle"
    name: str
    data: dict


def sources() -> list[Source]:
    """Every bundled mission and every vehicle preset, parsed."""
    found = [
        Source("mission", n, yaml.safe_load((BUNDLED_DIR / f"{n}.yaml").read_text())) for n in bundled_mission_names()
    ]
    found += [Source("vehicle", n, yaml.safe_load((PRESET_DIR / f"{n}.yaml").read_text())) for n in preset_names()]
    return found


# ---------------------------------------------------------------------------- fields
_SEGMENT_MODELS = {
    "hover": HoverSegment,
    "step": StepSegment,
    "circle": CircleSegment,
    "figure8": Figure8Segment,
    "waypoints": WaypointsSegment,
}
_MISSION_SECTIONS = {"limits": Limits, "geofence": Geofence, "land": Land}


def _model_at(kind: str, path: tuple, value) -> type | None:
    """The schema model of the mapping at ``path`` (None: not a model)."""
    if kind == "mission":
        if path == ():
            return MissionSpec
        if len(path) == 1 and path[0] in _MISSION_SECTIONS:
            return _MISSION_SECTIONS[path[0]]
        if len(path) == 2 and path[0] == "segments" and isinstance(value, dict):
            return _SEGMENT_MODELS.get(value.get("type"))
        return None
    if path == ():
        return VehicleParams
    if path == ("thrust",) and isinstance(value, dict):
        return {"quadratic": QuadraticThrust, "linear": LinearThrust}.get(value.get("kind"))
    if len(path) == 2 and path[0] == "rotors":
        return Rotor
    return None


def field_paths(source: Source) -> list[tuple]:
    """Every field of the file: each key and list element present, and each schema field at
    each mapping of the file that the file leaves out (an optional key to add)."""
    paths: list[tuple] = []

    def walk(value, path: tuple) -> None:
        if path:
            paths.append(path)
        if isinstance(value, dict):
            model = _model_at(source.kind, path, value)
            names = list(value)
            if model is not None:
                names += [n for n in model.model_fields if n not in value]
            for name in names:
                child = value.get(name)
                if name not in value and _model_at(source.kind, (*path, name), {}) is not None:
                    child = {}  # an absent section: its own fields are optional keys too
                walk(child, (*path, name))
        elif isinstance(value, list):
            for i, item in enumerate(value):
                walk(item, (*path, i))

    walk(source.data, ())
    return paths


def get_path(data, path: tuple, default=None):
    for part in path:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return default
    return data


# ---------------------------------------------------------------------------- mutations
def _deep(depth: int):
    value: object = 1.0
    for _ in range(depth):
        value = [value]
    return value


HOSTILE_NUMBERS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0.0, -0.0, -1.0, 1e6, 1e-9)
HOSTILE_OTHERS = (
    True,
    False,
    None,
    "",
    "x" * 5000,
    "1e6",
    "../../etc/passwd",
    "\x00\x01",
    [],
    {},
    [1.0, 2.0],
    {"a": 1.0},
    10**400,
    -(10**400),
)
SCALES = (0.0, -1.0, 1e-6, 1e-3, 0.1, 0.5, 0.99, 1.01, 2.0, 10.0, 1e3, 1e6)

values = st.one_of(
    st.sampled_from(HOSTILE_NUMBERS),
    st.sampled_from(HOSTILE_OTHERS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.text(max_size=12),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
    st.integers(min_value=1, max_value=60).map(_deep),
)


def mutations(original) -> st.SearchStrategy:
    """What may happen to a field holding ``original`` (None: the field is absent):
    ``("set", value)``, ``("scale", factor)`` and ``("quote", text or bool)`` for numbers (a
    number written as text, as ``true`` or as a quoted hostile number, which must never load),
    ``("delete",)``, ``("rename",)``."""
    options = [st.tuples(st.just("set"), values)]
    if isinstance(original, (int, float)) and not isinstance(original, bool):
        options.append(st.tuples(st.just("scale"), st.sampled_from(SCALES)))
        options.append(st.tuples(st.just("quote"), st.sampled_from((repr(original), "inf", "1e9", "nan", True))))
    if original is not None:
        options.append(st.tuples(st.just("delete")))
        options.append(st.tuples(st.just("rename")))
    return st.one_of(options)


def apply_mutation(data: dict, path: tuple, mutation: tuple) -> dict:
    mutant = copy.deepcopy(data)
    parent = mutant
    for part in path[:-1]:  # an absent section is created to hold the new key
        if isinstance(parent, dict) and not isinstance(parent.get(part), (dict, list)):
            parent[part] = {}
        parent = parent[part]
    key = path[-1]
    action = mutation[0]
    if action == "set":
        if isinstance(parent, list) and isinstance(key, int) and key >= len(parent):
            parent.append(mutation[1])
        else:
            parent[key] = mutation[1]
    elif action == "scale":
        parent[key] = parent[key] * mutation[1]
    elif action == "quote":
        parent[key] = mutation[1]
    elif action == "delete":
        del parent[key]
    elif action == "rename":
        value = parent.pop(key) if isinstance(parent, dict) else parent[key]
        if isinstance(parent, dict):
            parent[f"{key}_typo"] = value
        else:
            parent[key] = {"typo": value}
    return mutant


def describe_mutation(path: tuple, mutation: tuple) -> str:
    from offboard.input_file import join_key_path, quote

    what = mutation[0] if len(mutation) == 1 else f"{mutation[0]} {quote(mutation[1], 30)}"
    return f"{join_key_path(path)}: {what}"


# ---------------------------------------------------------------------------- running
@dataclass
class Outcome:
    status: str  # loaded | refused | traceback | hang | bad-message | inconsistent | number-as-text
    detail: str = ""


class _Hang(Exception):
    pass


@contextlib.contextmanager
def _time_limit(seconds: float | None):
    if not seconds or not hasattr(signal, "SIGALRM") or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expire(signum, frame):
        raise _Hang()

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


_PIECE_KEY = re.compile(r": (takeoff \(takeoff_altitude\)|land|segments\[\d+\] \([^)]*\)( lead-in)?): ")
_CLI_ERROR = "quad-offboard {command}: error: "


def key_names(path: tuple) -> set[str]:
    """What a message may call the mutated key: its name, its parents', ``segments[2]``."""
    names = set()
    for i, part in enumerate(path):
        if isinstance(part, str):
            names.add(part)
        elif i and isinstance(path[i - 1], str):
            names.add(f"{path[i - 1]}[{part}]")
    return names


def message_problem(message: str, command: str, origin: Path, path: tuple) -> str | None:
    """None when ``message`` is one line naming the file and the key (or the timeline piece
    the mutant breaks); else what is wrong with it."""
    if message.count("\n") != 1 or not message.endswith("\n"):
        return f"not one line: {message[:300]!r}"
    if not message.startswith(_CLI_ERROR.format(command=command)):
        return f"not an input error: {message[:300]!r}"
    if str(origin) not in message and not (_PIECE_KEY.search(message) and origin.name in message):
        return f"does not name the file {origin.name}: {message[:300]!r}"
    names = key_names(path)
    if not any(name in message for name in names) and not _PIECE_KEY.search(message):
        return f"names neither {sorted(names)} nor a timeline piece: {message[:300]!r}"
    return None


def _run_cli(argv: list[str]) -> tuple[int, str]:
    from offboard.cli import main

    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue()


def _prepare_fly(mission_path: Path, log_dir: Path) -> None:
    from offboard.cli import build_parser
    from offboard.cli.fly import prepare

    prepare(build_parser().parse_args(["fly", str(mission_path), "--log-dir", str(log_dir)]))


class _QuotingDumper(yaml.SafeDumper):
    """Writes every string quoted. PyYAML's own dumper leaves ``1e-09`` plain (to YAML 1.1 it is
    text), and the loader of these files reads a plain ``1e-09`` as the number (YAML 1.2): a
    number meant to be written as text would be a number again."""


_QuotingDumper.add_representer(str, lambda dumper, text: dumper.represent_scalar("tag:yaml.org,2002:str", text, "'"))


def write_mutant(source: Source, mutant: dict, directory: Path) -> tuple[Path, Path]:
    """(the mission file to run, the mutated file) in ``directory``."""
    text = yaml.dump(mutant, Dumper=_QuotingDumper, sort_keys=False)
    if source.kind == "mission":
        path = directory / f"{source.name}.yaml"
        path.write_text(text)
        return path, path
    vehicle = directory / "vehicle.yaml"
    vehicle.write_text(text)
    mission = yaml.safe_load((BUNDLED_DIR / f"{VEHICLE_TEST_MISSION}.yaml").read_text())
    mission["vehicle"] = vehicle.name
    mission_path = directory / f"{VEHICLE_TEST_MISSION}.yaml"
    mission_path.write_text(yaml.safe_dump(mission, sort_keys=False))
    return mission_path, vehicle


def run_mutant(source: Source, path: tuple, mutation: tuple, directory: Path, timeout: float | None = 10.0) -> Outcome:
    """``check`` the mutant, then ``fly`` it up to the socket, and classify what happened."""
    mutant = apply_mutation(source.data, path, mutation)
    mission_path, mutated = write_mutant(source, mutant, directory)
    log_dir = directory / "logs"
    try:
        with _time_limit(timeout):
            code, err = _run_cli(["check", str(mission_path)])
            if code == 0:
                try:
                    _prepare_fly(mission_path, log_dir)
                except Exception as error:  # classified, not hidden
                    return Outcome("inconsistent", f"check accepted, fly refused: {error}")
                if mutation[0] == "quote":
                    return Outcome("number-as-text", f"a number given as {mutation[1]!r} loaded")
                return Outcome("loaded")
            if code != 2:
                return Outcome("traceback", f"check exited {code}: {err[:300]}")
            problem = message_problem(err, "check", mutated, path)
            if problem:
                return Outcome("bad-message", problem)
            # fly's own input stage only: were it to accept, main() would go on and fly
            from offboard.cli import one_line
            from offboard.errors import InputError

            try:
                _prepare_fly(mission_path, log_dir)
            except InputError as error:
                if one_line(str(error)) != err.strip().removeprefix(_CLI_ERROR.format(command="check")):
                    return Outcome("inconsistent", f"check and fly refused differently: {error}")
            else:
                return Outcome("inconsistent", "check refused, fly's prepare accepted")
            if log_dir.exists():
                return Outcome("inconsistent", "fly's prepare wrote the log directory")
            return Outcome("refused", err.strip())
    except _Hang:
        return Outcome("hang", f"longer than {timeout} s")
    except BaseException as error:  # a traceback is what this tool counts
        if isinstance(error, KeyboardInterrupt):
            raise
        return Outcome("traceback", "".join(traceback.format_exception(error))[-1500:])


# ---------------------------------------------------------------------------- the tool
def main(argv: list[str] | None = None) -> int:
    from hypothesis import HealthCheck, given, seed, settings

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mutations", type=int, default=1000, help="how many mutants (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="hypothesis seed (default 0)")
    parser.add_argument("--timeout", type=float, default=10.0, help="a mutant slower than this is a hang [s]")
    parser.add_argument("--show", type=int, default=5, help="failures to print in full (default 5)")
    args = parser.parse_args(argv)

    fields = [(source, path) for source in sources() for path in field_paths(source)]
    counts: dict[str, int] = {}
    failures: list[tuple[str, str, str]] = []
    durations: list[float] = []
    started = time.perf_counter()

    with tempfile.TemporaryDirectory(prefix="fuzz-inputs-") as scratch:
        directory = Path(scratch)

        @settings(
            max_examples=args.mutations,
            deadline=None,
            database=None,
            derandomize=False,
            suppress_health_check=list(HealthCheck),
        )
        @given(data=st.data())
        def one(data):
            source, path = data.draw(st.sampled_from(fields))
            mutation = data.draw(mutations(get_path(source.data, path)))
            t0 = time.perf_counter()
            outcome = run_mutant(source, path, mutation, directory, args.timeout)
            durations.append(time.perf_counter() - t0)
            counts[outcome.status] = counts.get(outcome.status, 0) + 1
            if outcome.status not in ("loaded", "refused"):
                failures.append((f"{source.kind} {source.name}", describe_mutation(path, mutation), outcome.detail))

        seed(args.seed)(one)()

    total = sum(counts.values())
    durations.sort()
    print(
        f"fuzz_inputs: {total} mutants of {len(fields)} fields in {len({s.name for s, _ in fields})} files "
        f"({time.perf_counter() - started:.1f} s; per mutant median {1e3 * durations[len(durations) // 2]:.0f} ms, "
        f"max {1e3 * durations[-1]:.0f} ms)"
    )
    for status in ("loaded", "refused", "traceback", "hang", "bad-message", "inconsistent", "number-as-text"):
        print(f"  {status:<13s} {counts.get(status, 0)}")
    for where, mutation, detail in failures[: args.show]:
        print(f"\n{where}: {mutation}\n{detail}")
    return 0 if total and not failures else 1


if __name__ == "__main__":
    sys.exit(main())
