"""Fuzz the CLI with hostile logs, configs and rule packs (issue 13, acceptance: at least 1,000
cases find no traceback, hang or memory blow-up).

    python bench/fuzz_hostile.py [--seed 13] [--cases 1000] [--jobs 2] [--batch 40]
                                 [--in-process 25] [--kinds log config rules] [--only I ...]

Every case is generated from the seed and its number (`random.Random(f"{seed}:{i}")`), so a run
is repeatable and one case can be rebuilt alone (`--only I`):

- log: a copy of a seed log with one to three mutations: truncated at a random offset,
  random bytes flipped, a range zeroed, a chunk duplicated. The seeds are the sample logs
  (sample_bags/*.bag, *.mcap) and logs written once by tests/bagfactory.py into
  bench/.cache/fuzz_hostile/seeds/ (deterministic: the same spec every time): rosbag2 folders
  with a `.db3` and with a `.mcap` data file, a bare `.db3`, and a ROS1 bag with a jpeg
  camera (the --perception batches' frames). A rosbag2 folder case mutates its data file, its
  metadata.yaml (as text) or both;
- config: a TOML file of random keys of the real config sections (and the top-level keys,
  rule-pack parameters, unknown keys) with hostile values: huge, negative, NaN, infinities,
  wrong types, control characters, long strings; now and then the TOML text itself mutated;
- rules: a copy of a built-in pack (its .dl and .toml) with line and character mutations and
  hostile lines (Python in comments and strings, format fields, long names), passed as
  `--rules PATH.dl` (the copy borrows the built-in evidence function, `[pack] evidence`, so an
  unmutated copy runs as the built-in pack does).

Every process runs under RLIMIT_AS 2 GB. Config and rule cases audit sample_bags/clean_grid.bag
with `--rules traffic_light` (or the mutated pack) through `audit.cli.main`, `--in-process` of
them one after another in one process (a fresh interpreter's imports cost more than the case;
a case that hangs or kills its process is recorded as such and the rest go on in a new one).
Log cases are audited by `python -m audit ... --quiet`, `--batch` logs a process (a per-log
outcome each: the run goes on past a failed log), with `--rules traffic_light`; a batch is
run plainly, with `--perception` (the offline traffic-light model on every camera frame) or
with `--jobs 2` (the logs audited two at a time in worker processes), chosen from the seed
(MODES). A case is recorded with its exit code, seconds (a log's own seconds from
run-summary.json), the process's peak RSS (os.wait4, its --jobs workers included; for an
in-process case the process's peak so far), whether stderr has "Traceback" (the terminal),
whether the log's outcome carried a traceback file (an unexpected exception that the per-log
isolation caught: a bug to look at), and whether it hung (60 s a case; a
batch gets 60 s plus 60 s a log). The table goes to stdout, one row a case to
bench/.cache/fuzz_hostile/cases.csv; the failing cases' inputs are kept under
bench/.cache/fuzz_hostile/keep/.
"""

from __future__ import annotations

import argparse
import collections
import csv
import dataclasses
import json
import math
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "bench" / ".cache" / "fuzz_hostile"
SAMPLES = sorted(p for p in (ROOT / "sample_bags").iterdir() if p.suffix in (".bag", ".mcap"))
SEEDS = CACHE / "seeds"
# the seeds tests/bagfactory.py writes: name -> (form, camera)
GENERATED = {
    "r2_db3": ("rosbag2", "jpeg"),
    "r2_mcap": ("rosbag2-mcap", "png"),
    "bare.db3": ("db3", None),
    "camera.bag": ("ros1", "jpeg"),
}
MODES = {"plain": 0.5, "perception": 0.25, "jobs2": 0.25}  # how a batch of log cases is run
PACKS = ROOT / "datalog" / "packs"
CONFIG_LOG = ROOT / "sample_bags" / "clean_grid.bag"
ADDRESS_SPACE_BYTES = 2 << 30
CASE_TIMEOUT_S = 60.0
SHARES = {"log": 0.6, "config": 0.2, "rules": 0.2}


@dataclasses.dataclass
class Case:
    index: int
    kind: str
    detail: str
    path: Path  # the mutated log, config or .dl
    mode: str = "plain"  # how its run was made (a log batch: MODES)
    code: int = -1
    seconds: float = math.nan  # the case's own (a log's from run-summary.json, where it has one)
    process_seconds: float = math.nan  # the process that ran it (a batch's for a log)
    peak_rss_mb: float = math.nan
    traceback_terminal: bool = False
    traceback_file: bool = False
    hung: bool = False
    status: str = ""  # a log's run-summary status; for config and rules the first error line


# --- generating the cases ---------------------------------------------------------------


def _mutate_bytes(data: bytearray, rng: random.Random) -> list[str]:
    done = []
    for _ in range(rng.randint(1, 3)):
        n = len(data)
        if n < 16:
            break
        op = rng.choice(("truncate", "flip", "zero", "duplicate"))
        if op == "truncate":
            at = rng.randrange(n)
            del data[at:]
            done.append(f"truncate@{at}")
        elif op == "flip":
            k = rng.choice((1, 4, 64, 1024))
            for _ in range(k):
                data[rng.randrange(n)] ^= 1 << rng.randrange(8)
            done.append(f"flip{k}")
        elif op == "zero":
            at = rng.randrange(n)
            length = min(n - at, rng.choice((8, 256, 4096, 65536)))
            data[at : at + length] = bytes(length)
            done.append(f"zero@{at}+{length}")
        else:
            at = rng.randrange(n)
            length = min(n - at, rng.choice((16, 512, 8192, 131072)))
            to = rng.randrange(n)
            data[to:to] = data[at : at + length]
            done.append(f"dup@{at}+{length}->{to}")
    return done


def make_seeds() -> list[Path]:
    """The seed logs: the samples and the generated ones (written once, then reused)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from bagfactory import BagSpec, LightSpec, ObjectSpec, straight_path, write_bag

    SEEDS.mkdir(parents=True, exist_ok=True)
    frames = 120
    claims = [(k % 40 < 25, 1, 2) for k in range(frames)]  # red, then a flip to green
    seeds = []
    for name, (form, camera) in GENERATED.items():
        path = SEEDS / name
        if not path.exists():
            spec = BagSpec(
                frames=frames,
                ego_path=straight_path(6.0),
                objects=tuple(
                    ObjectSpec(track_id=10 + k, x0_m=15.0 * k, y0_m=3.5 * (k % 2), vx_mps=6.0)
                    for k in range(6)
                ),
                lights=(LightSpec(light_id=1, x_m=60.0, y_m=0.0),),
                light_claims={"/labels/traffic_light": claims},
                camera=camera,
                image_size=(64, 48),
                status={0: {1: 2}},
            )
            with tempfile.TemporaryDirectory(dir=SEEDS) as tmp:
                made = write_bag(Path(tmp) / name, spec, form)
                made.rename(path)  # whole or not there
        seeds.append(path)
    return [*SAMPLES, *seeds]


def _folder_data(folder: Path) -> Path:
    return next(p for p in sorted(folder.iterdir()) if p.suffix in (".db3", ".mcap"))


def make_log(i: int, rng: random.Random, folder: Path, seeds: Sequence[Path]) -> Case:
    src = rng.choice(seeds)
    if src.is_dir():  # a rosbag2 folder: its data file, its metadata.yaml or both
        path = folder / f"log{i:05d}"
        shutil.copytree(src, path)
        which = rng.choice(("data", "data", "data", "metadata", "both"))
        done = [which]
        if which in ("data", "both"):
            data_file = _folder_data(path)
            data = bytearray(data_file.read_bytes())
            done += _mutate_bytes(data, rng)
            data_file.write_bytes(bytes(data))
        if which in ("metadata", "both"):
            meta = path / "metadata.yaml"
            text, edits = _mutate_text(meta.read_text(encoding="utf-8"), rng)
            done += edits
            meta.write_text(text, encoding="utf-8")
        return Case(i, "log", f"{src.name}:{','.join(done)}", path)
    data = bytearray(src.read_bytes())
    done = _mutate_bytes(data, rng)
    path = folder / f"log{i:05d}{src.suffix}"
    path.write_bytes(bytes(data))
    return Case(i, "log", f"{src.name}:{','.join(done)}", path)


def _hostile_value(rng: random.Random, like: Any) -> Any:
    choices: list[Callable[[], Any]] = [
        lambda: 1e300,
        lambda: -1e300,
        lambda: 10**30,
        lambda: -(10**18),
        lambda: math.nan,
        lambda: math.inf,
        lambda: -math.inf,
        lambda: 0,
        lambda: -1,
        lambda: 0.0,
        lambda: 5e-324,
        lambda: True,
        lambda: "",
        lambda: "x" * rng.choice((1, 1000, 100000)),
        lambda: "\x1b]0;pwned\x07\n<img src=x onerror=alert(1)>",
        lambda: [1, 2, 3],
        lambda: {"a": 1},
        lambda: "{claimed:>50000000}",
        lambda: 2**63 - 1,
        lambda: rng.uniform(-1e6, 1e6),
    ]
    if isinstance(like, bool):
        choices.append(lambda: not like)
    elif isinstance(like, (int, float)):
        choices += [lambda: like * rng.choice((-1, 1e3, 1e9, 1e-9)), lambda: str(like)]
    elif isinstance(like, str):
        choices += [lambda: like.upper(), lambda: like + "\0"]
    return rng.choice(choices)()


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return (
            "nan"
            if math.isnan(value)
            else ("inf" if value > 0 else "-inf")
            if math.isinf(value)
            else repr(value)
        )
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def _config_fields() -> dict[str, dict[str, Any]]:
    from audit.config import _SECTIONS  # the real sections and their defaults

    return {
        name: {f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)}
        for name, cls in _SECTIONS.items()
    }


def _pack_params() -> dict[str, dict[str, Any]]:
    import tomllib

    out: dict[str, dict[str, Any]] = {}
    for toml in sorted(PACKS.glob("*.toml")):
        params = tomllib.loads(toml.read_text()).get("params", {})
        out[toml.stem] = {k: v.get("default", 0) for k, v in params.items()}
    return out


def make_config(
    i: int,
    rng: random.Random,
    folder: Path,
    fields: dict[str, dict[str, Any]],
    params: dict[str, dict[str, Any]],
) -> Case:
    tables: dict[str, dict[str, Any]] = collections.defaultdict(dict)
    top: dict[str, Any] = {}
    for _ in range(rng.randint(1, 4)):
        where = rng.random()
        if where < 0.7:
            section = rng.choice(sorted(fields))
            key = rng.choice(sorted(fields[section]))
            tables[section][key] = _hostile_value(rng, fields[section][key])
        elif where < 0.8:
            pack = rng.choice(sorted(params))
            key = rng.choice(sorted(params[pack]) or ["x"])
            tables[f"rules.{pack}"][key] = _hostile_value(rng, params[pack].get(key, 0))
        elif where < 0.9:
            key = rng.choice(("frames_per_kb", "workers"))
            top[key] = _hostile_value(rng, 1)
        elif where < 0.95:
            tables["topics"][rng.choice(("ego_odometry", "objects", "camera", "nope"))] = (
                _hostile_value(rng, "/t")
            )
        else:
            tables[rng.choice(sorted(fields))][f"unknown_{rng.randrange(99)}"] = 1
    lines = [f"{k} = {_toml_value(v)}" for k, v in top.items()]
    for name, values in tables.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    text = "\n".join(lines) + "\n"
    detail = ";".join(ln[:80] for ln in lines)
    if rng.random() < 0.1:  # the TOML text itself broken
        raw = bytearray(text.encode())
        _mutate_bytes(raw, rng)
        text = raw.decode("utf-8", errors="replace")
        detail = "text-mutated:" + detail
    path = folder / f"config{i:05d}.toml"
    path.write_text(text, encoding="utf-8")
    return Case(i, "config", detail, path)


HOSTILE_LINES = (
    '"""',
    "'''",
    "import os",
    "__import__('os').system('id > pwned')",
    "# __import__('os').system('id > pwned')",
    "x(A) <= y(A) & (A == __import__('os'))",
    "{__class__}",
    "{claimed.__class__.__mro__}",
    "{claimed:>50000000}",
    "{{",
    "}",
    "red(F) <= red(F)",
    "z" * 5000 + "(F) <= claim_light(F, S, L)",
    "é(F) <= claim_light(F, S, L)",
    "\x1b[2J",
    "[pack]",
    "[[subrules]]",
    'id = "red_queue"',
    "requires = 7",
    "default = 1e400",
    "\0",
)


def _mutate_text(text: str, rng: random.Random) -> tuple[str, list[str]]:
    lines = text.split("\n")
    done = []
    for _ in range(rng.randint(1, 3)):
        op = rng.choice(("delete", "duplicate", "swap", "insert", "char", "replace"))
        at = rng.randrange(max(len(lines), 1))
        if not lines:
            lines = [""]
        if op == "delete":
            del lines[at]
        elif op == "duplicate":
            lines.insert(at, lines[at])
        elif op == "swap":
            other = rng.randrange(len(lines))
            lines[at], lines[other] = lines[other], lines[at]
        elif op == "insert":
            lines.insert(at, rng.choice(HOSTILE_LINES))
        elif op == "char" and lines[at]:
            pos = rng.randrange(len(lines[at]))
            ch = rng.choice("(){}[]<=>&|,.;:'\"#\\~!%$ \t_0aZ\u202e")
            lines[at] = lines[at][:pos] + ch + lines[at][pos + rng.randint(0, 1) :]
        else:  # a number or a name somewhere replaced
            words = lines[at].split(" ")
            k = rng.randrange(len(words))
            words[k] = str(rng.choice(("-1", "1e300", "nan", "99999999999", '"', "F", "_")))
            lines[at] = " ".join(words)
        done.append(f"{op}@{at}")
    return "\n".join(lines), done


def make_rules(i: int, rng: random.Random, folder: Path) -> Case:
    pack = rng.choice(sorted(p.stem for p in PACKS.glob("*.dl")))
    here = folder / f"rules{i:05d}"
    here.mkdir()
    dl, toml = (PACKS / f"{pack}.dl").read_text(), (PACKS / f"{pack}.toml").read_text()
    # a user's copy borrows the built-in evidence function (as docs/ARCHITECTURE.md says);
    # unmutated, it loads and runs like the built-in pack
    toml = toml.replace("builtin_evidence =", "evidence =", 1)
    which = rng.choice(("dl", "toml", "both"))
    detail = [pack, which]
    if which in ("dl", "both"):
        dl, done = _mutate_text(dl, rng)
        detail += done
    if which in ("toml", "both"):
        toml, done = _mutate_text(toml, rng)
        detail += done
    (here / f"{pack}.dl").write_text(dl, encoding="utf-8")
    (here / f"{pack}.toml").write_text(toml, encoding="utf-8")
    return Case(i, "rules", ":".join(detail), here / f"{pack}.dl")


def make_cases(seed: int, n: int, folder: Path) -> list[Case]:
    fields, params, seeds = _config_fields(), _pack_params(), make_seeds()
    kinds = [k for k, share in SHARES.items() for _ in range(round(share * n))][:n]
    kinds += ["log"] * (n - len(kinds))
    random.Random(seed).shuffle(kinds)
    cases = []
    for i, kind in enumerate(kinds):
        rng = random.Random(f"{seed}:{i}")
        if kind == "log":
            cases.append(make_log(i, rng, folder, seeds))
        elif kind == "config":
            cases.append(make_config(i, rng, folder, fields, params))
        else:
            cases.append(make_rules(i, rng, folder))
    return cases


# --- running them ---------------------------------------------------------------------------


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE_BYTES, ADDRESS_SPACE_BYTES))


@dataclasses.dataclass
class Ran:
    code: int
    seconds: float
    peak_rss_mb: float
    stderr: str
    hung: bool


def run_audit(args: Sequence[str], out: Path, timeout_s: float) -> Ran:
    """`python -m audit ARGS --out OUT --quiet` under the limits; its own peak RSS from wait4."""
    return run_python(["-m", "audit", *args, "--out", str(out), "--quiet"], out, timeout_s)


def run_python(
    args: Sequence[str], out: Path, timeout_s: float, per_line: Path | None = None
) -> Ran:
    """`python ARGS` under the limits, killed past `timeout_s` (with `per_line`: past
    CASE_TIMEOUT_S without a new line in that file, a case that hangs)."""
    err_path = out.with_suffix(".stderr")
    t0 = time.perf_counter()
    with err_path.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, *args],
            stdout=subprocess.DEVNULL,
            stderr=err,
            cwd=ROOT,
            preexec_fn=_limits,
            start_new_session=True,
        )
        hung = False
        last, lines = time.perf_counter(), 0
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            now = time.perf_counter()
            if per_line is not None and per_line.exists():
                n = per_line.read_bytes().count(b"\n")
                if n != lines:
                    last, lines = now, n
            if now - t0 > timeout_s or (per_line is not None and now - last > CASE_TIMEOUT_S):
                hung = True
                os.killpg(proc.pid, signal.SIGKILL)
                _, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.05)
        proc.returncode = os.waitstatus_to_exitcode(status)  # Popen must not wait again
    seconds = time.perf_counter() - t0
    stderr = err_path.read_text(errors="replace")
    return Ran(proc.returncode, seconds, usage.ru_maxrss / 1024, stderr, hung)


# Config and rule-pack cases run `--in-process` at a time in one process, each through
# `audit.cli.main` as the tests call it (a fresh interpreter costs 4 to 5 CPU seconds of
# imports, more than the case): before each case the driver writes its number to the results
# file, after it one JSON line. A case that hangs or kills its process is the one started and
# not finished; the cases after it go on in a new process.
_DRIVER = r"""
import contextlib, io, json, resource, sys, time
from audit.cli import main

results = open(sys.argv[2], "a", buffering=1)
for case in json.loads(open(sys.argv[1]).read()):
    print(json.dumps({"start": case["index"]}), file=results)
    err = io.StringIO()
    t0 = time.perf_counter()
    escaped = ""
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(case["args"])
        except SystemExit as done:
            code = done.code if isinstance(done.code, int) else 2
        except BaseException as bug:  # what the CLI let through: a traceback on the terminal
            import traceback
            escaped = "Traceback (escaped main)\n" + "".join(traceback.format_exception(bug))
            code = -1
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"done": case["index"], "code": code, "seconds": time.perf_counter() - t0,
                      "peak_rss_mb": peak, "stderr": escaped + err.getvalue()}), file=results)
"""


def _single_args(case: Case, out: Path) -> list[str]:
    if case.kind == "config":
        args = [str(CONFIG_LOG), "--config", str(case.path), "--rules", "traffic_light"]
    else:
        args = [str(CONFIG_LOG), "--rules", str(case.path)]
    return [*args, "--out", str(out), "--quiet"]


def _finish_single(
    case: Case, code: int, seconds: float, rss: float, stderr: str, out: Path
) -> None:
    case.code, case.seconds, case.process_seconds, case.peak_rss_mb = code, seconds, seconds, rss
    case.traceback_terminal = "Traceback" in stderr
    errors = [ln for ln in stderr.splitlines() if ln.startswith("audit: error:")]
    case.status = errors[0][:160] if errors else "ok"
    case.traceback_file = any(out.glob("*/traceback.txt"))
    if case.hung or case.traceback_terminal or case.traceback_file or code not in (0, 1, 2):
        keep(case, stderr)
    shutil.rmtree(out, ignore_errors=True)


def run_in_process(cases: list[Case], work: Path) -> list[Case]:
    """The cases through `audit.cli.main` in as few processes as hangs and crashes allow."""
    todo = list(cases)
    by_index = {c.index: c for c in cases}
    while todo:
        tag = f"inproc{todo[0].index:05d}"
        plan, results = work / f"{tag}.json", work / f"{tag}.results"
        outs = {c.index: work / f"out{c.index:05d}" for c in todo}
        plan.write_text(
            json.dumps([{"index": c.index, "args": _single_args(c, outs[c.index])} for c in todo])
        )
        ran = run_python(
            ["-c", _DRIVER, str(plan), str(results)],
            work / tag,
            CASE_TIMEOUT_S * (1 + len(todo)),
            per_line=results,
        )
        started: int | None = None
        finished = set()
        for line in results.read_text().splitlines() if results.exists() else []:
            row = json.loads(line)
            if "start" in row:
                started = row["start"]
                continue
            case = by_index[row["done"]]
            finished.add(case.index)
            started = None
            _finish_single(
                case,
                row["code"],
                row["seconds"],
                row["peak_rss_mb"],
                row["stderr"],
                outs[case.index],
            )
        if started is not None:  # it hung, or its process died under it
            case = by_index[started]
            case.hung = ran.hung
            finished.add(case.index)
            _finish_single(
                case,
                ran.code if not ran.hung else -9,
                ran.seconds,
                ran.peak_rss_mb,
                ran.stderr + ("" if ran.hung else "\n(the process died in this case)"),
                outs[case.index],
            )
        todo = [c for c in todo if c.index not in finished]
    return cases


MODE_ARGS = {"plain": [], "perception": ["--perception"], "jobs2": ["--jobs", "2"]}


def batch_mode(seed: int, k: int) -> str:
    rng = random.Random(f"{seed}:batch:{k}")
    return rng.choices(list(MODES), weights=list(MODES.values()))[0]


def run_batch(cases: list[Case], work: Path, mode: str) -> list[Case]:
    out = work / f"batch{cases[0].index:05d}"
    timeout = CASE_TIMEOUT_S * (1 + len(cases))
    args = [*(str(c.path) for c in cases), "--rules", "traffic_light", *MODE_ARGS[mode]]
    ran = run_audit(args, out, timeout)
    try:
        entries = {
            b["input"]: b for b in json.loads((out / "run-summary.json").read_text())["bags"]
        }
    except (OSError, ValueError, KeyError):
        entries = {}
    for c in cases:
        e = entries.get(str(c.path))
        c.mode = mode
        c.code, c.peak_rss_mb, c.process_seconds = ran.code, ran.peak_rss_mb, ran.seconds
        c.traceback_terminal = "Traceback" in ran.stderr
        c.seconds = float(e["seconds"]) if e and "seconds" in e else math.nan
        c.status = (
            f"{e['status']}:{e.get('error_type', '')}" if e else "missing from run-summary.json"
        )
        c.traceback_file = bool(e and e.get("traceback"))
        c.hung = (ran.hung and e is None) or (e is not None and c.seconds > CASE_TIMEOUT_S)
        if c.hung or c.traceback_file or c.traceback_terminal or e is None:
            keep(c, ran.stderr)
            if e and e.get("traceback"):
                shutil.copy(e["traceback"], CACHE / "keep" / f"{c.path.name}.traceback.txt")
    shutil.rmtree(out, ignore_errors=True)
    return cases


def keep(case: Case, stderr: str) -> None:
    dest = CACHE / "keep"
    dest.mkdir(parents=True, exist_ok=True)
    src = case.path.parent if case.kind == "rules" else case.path
    if src.is_dir():
        shutil.copytree(src, dest / src.name, dirs_exist_ok=True)
    else:
        shutil.copy(src, dest / src.name)
    (dest / f"{src.name}.stderr").write_text(stderr)


# --- the report -----------------------------------------------------------------------------


def _seed_format(case: Case) -> str:
    """The container a log case was made from: bag, mcap, db3, rosbag2-db3, rosbag2-mcap."""
    seed = case.detail.split(":", 1)[0]
    if seed in GENERATED and GENERATED[seed][0].startswith("rosbag2"):
        return "rosbag2-mcap" if GENERATED[seed][0].endswith("mcap") else "rosbag2-db3"
    return Path(seed).suffix.lstrip(".") or "?"


def summarise(cases: Sequence[Case], wall_s: float) -> str:
    rows = [
        "kind             cases  tracebacks(term)  tracebacks(file)  hangs  exit 0/1/2/other  "
        "max RSS MB  max s  max process s"
    ]
    formats = sorted({_seed_format(c) for c in cases if c.kind == "log"})
    groups = ["log", *(f"log/{m}" for m in MODES), *(f"log/{f}" for f in formats)]
    for kind in (*groups, "config", "rules", "all"):
        sel = [
            c
            for c in cases
            if kind in ("all", c.kind, f"{c.kind}/{c.mode}", f"{c.kind}/{_seed_format(c)}")
        ]
        if not sel:
            continue
        codes = collections.Counter(c.code if c.code in (0, 1, 2) else "other" for c in sel)
        if kind.startswith("log"):  # a batch's exit code is the run's; each log's own outcome
            codes = collections.Counter(c.status.split(":")[0] for c in sel)
        exits = "/".join(str(codes.get(k, 0)) for k in (0, 1, 2, "other"))
        if kind.startswith("log"):
            exits = f"ok {codes.get('ok', 0)} failed {codes.get('failed', 0)}"
        rss = max((c.peak_rss_mb for c in sel if not math.isnan(c.peak_rss_mb)), default=0)
        secs = max((c.seconds for c in sel if not math.isnan(c.seconds)), default=0)
        proc_s = max(
            (c.process_seconds for c in sel if not math.isnan(c.process_seconds)), default=0
        )
        rows.append(
            f"{kind:16} {len(sel):5}  {sum(c.traceback_terminal for c in sel):16}  "
            f"{sum(c.traceback_file for c in sel):16}  {sum(c.hung for c in sel):5}  "
            f"{exits:>16}  {rss:10.0f}  {secs:5.1f}  {proc_s:13.1f}"
        )
    rows.append(f"wall {wall_s:.0f} s")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--batch", type=int, default=40, help="log cases audited by one process")
    ap.add_argument(
        "--in-process", type=int, default=25, help="config and rule cases run by one process"
    )
    ap.add_argument("--only", type=int, nargs="*", help="run only these case numbers")
    ap.add_argument("--kinds", nargs="*", choices=sorted(SHARES), help="run only these kinds")
    args = ap.parse_args(argv)
    CACHE.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fuzz_hostile_") as tmp:
        work = Path(tmp)
        cases = make_cases(args.seed, args.cases, work)
        if args.only is not None:
            cases = [c for c in cases if c.index in set(args.only)]
        if args.kinds:
            cases = [c for c in cases if c.kind in args.kinds]
        logs = [c for c in cases if c.kind == "log"]
        units: list[Callable[[], list[Case]]] = []
        for k in range(0, len(logs), args.batch):
            mode = batch_mode(args.seed, k // args.batch)
            units.append(lambda b=logs[k : k + args.batch], m=mode: run_batch(b, work, m))
        singles = [c for c in cases if c.kind != "log"]
        units += [
            (lambda b=singles[k : k + args.in_process]: run_in_process(b, work))
            for k in range(0, len(singles), args.in_process)
        ]
        t0 = time.perf_counter()
        done: list[Case] = []
        with ThreadPoolExecutor(args.jobs) as pool:
            for k, result in enumerate(pool.map(lambda u: u(), units)):
                done += result
                print(
                    f"[{k + 1}/{len(units)}] {len(done)} cases, {time.perf_counter() - t0:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )
        wall = time.perf_counter() - t0
    done.sort(key=lambda c: c.index)
    with (CACHE / "cases.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        names = [fl.name for fl in dataclasses.fields(Case)]
        writer.writerow(names)
        for c in done:
            writer.writerow([getattr(c, n) for n in names])
    print(f"seed {args.seed}, {len(done)} cases ({len(units)} processes)")
    print(summarise(done, wall))
    bad = [c for c in done if c.hung or c.traceback_terminal or c.traceback_file]
    for c in bad:
        print(f"  case {c.index} {c.kind} {c.detail[:100]}: code {c.code} {c.status}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
