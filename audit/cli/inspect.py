"""The inspection commands: `audit list-rules`, `explain`, `list-models`, `list-formats`,
`list-writers`."""

from __future__ import annotations

import argparse

from audit.cli.registry import command
from audit.cli.terminal import for_terminal, lines_for_terminal


def _setup_list_rules(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pack", help="only this rule pack: a name, or the path of a pack's .dl")


@command("list-rules", "List rule packs and their rules.", _setup_list_rules)
def list_rules_cmd(args: argparse.Namespace) -> int:
    from datalog import list_packs, load_pack

    for name in [args.pack] if args.pack else list_packs():
        pack = load_pack(name)  # a RuleError is one line and exit 2 (audit.cli.main.main)
        print(for_terminal(f"{pack.name}: {pack.description}"))
        for rule in pack.rule_specs:
            print(for_terminal(f"  {rule.id:<36} [{rule.severity}] {rule.description}"))
    return 0


def _setup_explain(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "rule", metavar="RULE", help="a rule id such as traffic_light.green_contradicted"
    )
    p.add_argument(
        "--pack",
        metavar="PATH",
        help="the pack's .dl, for a rule of a pack of your own (as given to --rules)",
    )


@command(
    "explain", "Explain one rule: defaults, exceptions, parameters, rule text.", _setup_explain
)
def explain_cmd(args: argparse.Namespace) -> int:
    from datalog import explain_rule

    print(
        lines_for_terminal(explain_rule(args.rule, args.pack))
    )  # an unknown rule: RuleError, one line (audit.cli.main.main)
    return 0


@command("list-models", "List registered perception models.", lambda p: None)
def list_models_cmd(args: argparse.Namespace) -> int:
    from perception import list_models

    for name in list_models():
        print(name)
    return 0


@command("list-formats", "List the log formats ingest understands.", lambda p: None)
def list_formats_cmd(args: argparse.Namespace) -> int:
    from audit.ingest import list_formats

    for name in list_formats():
        print(name)
    return 0


@command("list-writers", "List the report writers.", lambda p: None)
def list_writers_cmd(args: argparse.Namespace) -> int:
    from reports import list_writers

    for name in list_writers():
        print(name)
    return 0
