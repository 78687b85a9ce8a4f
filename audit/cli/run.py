"""`audit LOG ...` (`audit run`): audit logs, write their folders and the run's summary."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from audit.cli.main import EXIT_CODES
from audit.cli.progress import Progress
from audit.cli.registry import command
from audit.cli.terminal import for_terminal
from audit.config import (
    INVOKE_CLAIMS,
    INVOKE_MODES,
    UNCERTAINTY_KINDS,
    AuditConfig,
    build_config,
)
from audit.errors import ConfigError

if TYPE_CHECKING:
    from audit.run.ray_executor import RayExecutor, RayOptions

RUN_EPILOG = (
    """\
examples:
  audit sample_bags/town_spider_200_rain.mcap
  audit logs/*.mcap --out nightly/2026-12-13 --rules traffic_light
  audit /data/drives/2026-12-13/ --jobs 2       every log under the folder
  audit robot.bag --topic ego_odometry=/husky_velocity_controller/odom
  audit town.bag --perception --invoke uncertainty

outputs, one folder per log: <out>/<log name>/
  findings.csv   one row per incident (schema: docs/findings.md)
  frames.csv     per frame and claim stream: claimed, inferred, corrected
  report.md      summary per rule and source, then every incident explained, with pictures
  summary.json   counts, evidence coverage, inputs, versions, timings, warnings
  timeline.mcap  findings and per-frame verdicts on the log's clock (a Foxglove timeline)
and <out>/run-summary.json over all logs (for nightly jobs), <out>/index.md (for people).

"""
    + EXIT_CODES
)


def setup_run(p: argparse.ArgumentParser) -> None:
    p.epilog = RUN_EPILOG
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        type=Path,
        help="ROS1 .bag, rosbag2 folder, bare .mcap / .db3 file, or a folder of logs "
        "(searched recursively, in name order; hidden and audit output folders are skipped)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("audit-out"), help="output folder (default: audit-out)"
    )
    p.add_argument("--config", type=Path, help="TOML config file (docs/config.md)")
    p.add_argument(
        "--rules",
        action="append",
        metavar="PACK",
        help="a rule pack to run, by name or path of a .dl file; repeat for several "
        "(--rules traffic_light --rules obstacle; default: all built-in; see audit list-rules)",
    )
    p.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="ROLE=NAME",
        help="remap a role of the log contract to a topic (repeatable)",
    )
    p.add_argument(
        "--perception",
        action="store_true",
        help="run the offline traffic-light model; adds claim stream offline/traffic_light",
    )
    p.add_argument(
        "--invoke",
        choices=INVOKE_MODES,
        help="reason on every frame, or only where model uncertainty passes the "
        "threshold (needs --perception)",
    )
    p.add_argument(
        "--threshold",
        metavar="dynamic|calibrated|VALUE",
        help="uncertainty threshold: 'dynamic' (a fraction of the bag's mean, the "
        "default), 'calibrated' (a quantile of the model's uncertainty on its own "
        "validation frames) or a number",
    )
    p.add_argument(
        "--uncertainty",
        choices=UNCERTAINTY_KINDS,
        help="which uncertainty --invoke uncertainty gates on ([invoke] uncertainty, default "
        "aleatoric): the paper's aleatoric or epistemic, the feature distance to the "
        "training data, or the temporal spread of the answer over neighbouring frames",
    )
    p.add_argument(
        "--invoke-claims",
        choices=INVOKE_CLAIMS,
        help="which model claims --invoke uncertainty checks ([invoke] claims, default all): "
        "'not_red' reasons only where the model says the light is not red, looking for the "
        "reds it missed, and never checks a red claim",
    )
    p.add_argument(
        "--merge-gap",
        type=float,
        metavar="SECONDS",
        help="join firings of one rule on one source at most this far apart into one "
        "finding ([report] merge_gap_s, default 1.0; 0: every silent frame splits)",
    )
    p.add_argument("--workers", type=int, help="processes for the reasoning windows")
    if p.prog == "audit run":  # `audit eval` audits its logs one by one
        # a stop while the parser is built (audit.cli.main) still leaves the run's summary
        p.set_defaults(on_early_stop=lambda args: stopped_before_the_first_log(args.out, args.logs))
        p.add_argument(
            "--jobs",
            type=int,
            default=1,
            metavar="N",
            help="audit N logs at once, each in its own process (default 1; each log's "
            "reasoning then runs in one process)",
        )
        add_executor_options(p)
    if p.prog == "audit run":
        p.add_argument(
            "--force",
            action="store_true",
            help="audit every log again, also those unchanged since their last good audit "
            "(by default a log whose content and audit fingerprints match the record in its "
            "folder is skipped)",
        )
        p.add_argument(
            "--verify",
            action="store_true",
            help="compare whole-file hashes to decide that a log is unchanged (default: size, "
            "time and the hash of its start and end, where its index or footer is)",
        )
    p.add_argument("--quiet", action="store_true", help="no progress output")


def add_executor_options(p: argparse.ArgumentParser) -> None:
    """--executor and the Ray executor's options (docs/fleet.md)."""
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="where the logs are audited: 'local' (this machine; --jobs) or 'ray' (a Ray "
        "cluster, one task per log; needs the [ray] extra; docs/fleet.md)",
    )
    p.add_argument(
        "--ray-address",
        metavar="auto|HOST:PORT",
        help="the Ray cluster to run on (default: RAY_ADDRESS, else a Ray started on this "
        "machine for the run)",
    )
    p.add_argument(
        "--ray-cpus-per-log",
        type=float,
        metavar="N",
        help="CPUs each log's Ray task asks for (default 1; also its model's torch threads)",
    )
    p.add_argument(
        "--ray-memory-per-log",
        type=float,
        metavar="GIB",
        help="memory each log's Ray task asks for, in GiB (default: no request)",
    )
    p.add_argument(
        "--log-timeout",
        type=float,
        metavar="SECONDS",
        help="with --executor ray: a log not audited within this time fails alone",
    )


def ray_options(args: argparse.Namespace) -> RayOptions | None:
    """The Ray executor's options from the command line, checked; None for --executor local
    (where any Ray option is an error: it would be silently ignored)."""
    given = [
        opt
        for opt, value in (
            ("--ray-address", args.ray_address),
            ("--ray-memory-per-log", args.ray_memory_per_log),
            ("--log-timeout", args.log_timeout),
            ("--ray-cpus-per-log", args.ray_cpus_per_log),
        )
        if value is not None
    ]
    if args.executor != "ray":
        if given:
            raise ConfigError(f"{given[0]}: needs --executor ray")
        return None
    if args.jobs != 1:
        raise ConfigError(
            f"--jobs {args.jobs}: --jobs is the local executor's; with --executor ray the "
            "cluster's CPUs and --ray-cpus-per-log set how many logs run at once"
        )
    for opt, value in (
        ("--ray-cpus-per-log", args.ray_cpus_per_log),
        ("--ray-memory-per-log", args.ray_memory_per_log),
        ("--log-timeout", args.log_timeout),
    ):
        if value is not None and not (value > 0 and math.isfinite(value)):
            raise ConfigError(f"{opt} {value:g}: expected a finite number above 0")
    from audit.run.ray_executor import RayOptions

    return RayOptions(
        address=args.ray_address,
        cpus_per_log=1.0 if args.ray_cpus_per_log is None else args.ray_cpus_per_log,
        memory_per_log_gib=args.ray_memory_per_log,
        log_timeout_s=args.log_timeout,
    )


def ensure_out(out: Path) -> None:
    """Create the output folder up front: an unwritable --out is one error, before any work."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--out {out}: cannot create the output folder ({err.strerror})") from err
    if not os.access(out, os.W_OK):
        raise ConfigError(f"--out {out}: the output folder is not writable")


def find_logs(args: argparse.Namespace) -> list[tuple[Path, Path | None]]:
    """The LOG arguments with each folder of logs replaced by the logs under it, each log with
    its input root (the folder it was found under; None when named directly)."""
    from audit.run.identity import find_logs_with_roots

    return find_logs_with_roots(args.logs, skip=[args.out])


@command("run", "Audit driving logs (the default: `audit LOG` is `audit run LOG`).", setup_run)
def run(args: argparse.Namespace) -> int:
    from audit.errors import RunInterrupted, RunStopped
    from audit.run import interrupt

    logs: list[Path] = list(args.logs)
    cfg: AuditConfig | None = None
    executor: RayExecutor | None = None  # --executor ray: the cluster's connection
    try:
        # the heavy imports (pandas, pyDatalog, rosbags): a stop may land in them
        from audit.errors import one_line_errors
        from audit.run.fingerprint import Incremental, audit_fingerprint
        from audit.run.identity import identities
        from audit.run.run_summary import (
            RunInfo,
            bag_entry,
            run_summary,
            write_run_summary,
            write_stopped_summary,
        )
        from audit.run.runner import run_audit
        from audit.store import append_run
        from reports.errors import ReportError

        run_info = RunInfo()  # the run's id and start time (run-summary.json)
        cfg = build_config(args)
        found = find_logs(args)
        logs = [log for log, _root in found]
        names = identities(found)  # each log's folder and `bag` value, from that log alone
        if args.jobs < 1:
            raise ConfigError(f"--jobs {args.jobs}: expected 1 or more")
        options = ray_options(args)
        ensure_out(args.out)
        if options is not None:  # connected before the first log: a bad address is one line
            from audit.run.ray_executor import RayExecutor

            executor = RayExecutor.connect(options)
    except KeyboardInterrupt:
        stopped_before_the_first_log(args.out, logs, cfg)
        args.stop_recorded = True
        raise
    try:
        incremental = Incremental(
            audit_fingerprint(cfg), run_info.run_id, force=args.force, verify=args.verify
        )
    except Exception as err:  # an unknown rule pack: the same for every log, as in the run
        if not isinstance(err, one_line_errors()):
            raise
        write_stopped_summary(args.out, logs, cfg, [], str(err), 2, run_info)
        raise
    progress = Progress(len(logs), args.quiet, args.out)
    try:
        if executor is not None:
            outcomes = executor.run(
                logs, cfg, args.out, progress, names=names, incremental=incremental
            )
        else:
            outcomes = run_audit(
                logs, cfg, args.out, progress, jobs=args.jobs, names=names, incremental=incremental
            )
    except RunInterrupted as stop:
        # Ctrl-C or a scheduler's SIGTERM: the nightly job still learns what got done
        reason = interrupt.describe()
        code = interrupt.exit_code()
        write_stopped_summary(args.out, logs, cfg, stop.outcomes, reason, code, run_info)
        args.stop_recorded = True
        raise
    except RunStopped as stop:
        # the same for every log (a config, rule pack or model problem): the run stops, and a
        # nightly job still finds its summary: the logs done before it, and the line why
        write_stopped_summary(args.out, logs, cfg, stop.outcomes, str(stop), 2, run_info)
        raise
    finally:
        progress.close()
        if executor is not None:
            executor.close()
    bags = [bag_entry(outcome, cfg, args.out) for outcome in outcomes]
    summary = run_summary(logs, cfg, bags, run_info)
    try:  # the night in the findings store (audit.store): all of it, or nothing
        append_run(args.out, summary)
    except ReportError as err:
        print(f"audit: error: {for_terminal(err)}", file=sys.stderr)
        summary.update(exit_code=2, success=False, store_error=str(err))
    write_run_summary(args.out, summary)
    if not args.quiet and len(logs) > 1:
        n_skipped = summary["statistics"]["skipped"]
        skipped = f" ({n_skipped} of them unchanged: skipped)" if n_skipped else ""
        print(
            for_terminal(
                f"{len(logs)} logs: {len(logs) - summary['failed']} audited{skipped} "
                f"({summary['logs_with_findings']} with findings), {summary['failed']} failed "
                f"-> {args.out / 'run-summary.json'}"
            ),
            file=sys.stderr,
        )
    return int(summary["exit_code"])


def stopped_before_the_first_log(
    out: Path, logs: list[Path], cfg: AuditConfig | None = None
) -> None:
    """A stop while the run is set up (the imports, the config, the search for logs) still
    leaves run-summary.json, every log `not audited`, where --out can be written."""
    from audit.run import interrupt
    from audit.run.run_summary import write_stopped_summary
    from reports.errors import ReportError

    with contextlib.suppress(ConfigError, ReportError):
        ensure_out(out)
        reason, code = interrupt.describe(), interrupt.exit_code()
        write_stopped_summary(out, logs, cfg or AuditConfig(), [], reason, code)
