"""The rule linter: turns pyDatalog's silent traps into RuleErrors at load time.

pyDatalog accepts rules that never fire (a negation before its variable is bound returns
nothing), loops for ever on a cycle through negation, and treats `_` as one shared variable
(notes/datalog-engines.md). Rules are parsed here with Python's own parser (pyDatalog rule
text is Python syntax: `head(X) <= a(X) & ~b(X) & (X > 3)`) and checked before any engine
sees them. The linter imports no pyDatalog.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from datalog.errors import RuleError

FRAME_ARG = "F"  # argument name of the frame index in datalog.vocab.SIGNALS
_PREDICATE = re.compile(r"[a-z][a-z0-9_]*")
_VARIABLE = re.compile(r"[A-Z_][A-Za-z0-9_]*")


@dataclass(frozen=True)
class Var:
    name: str


Term = Var | int | str


@dataclass(frozen=True)
class Atom:
    pred: str
    args: tuple[Term, ...]
    negated: bool = False

    @property
    def arity(self) -> int:
        return len(self.args)

    def variables(self) -> list[str]:
        return [a.name for a in self.args if isinstance(a, Var)]


@dataclass(frozen=True)
class Comparison:
    op: str
    lhs: Term
    rhs: Term

    def variables(self) -> list[str]:
        return [t.name for t in (self.lhs, self.rhs) if isinstance(t, Var)]


Literal = Atom | Comparison


@dataclass(frozen=True)
class ParsedRule:
    line: int  # 1-based line of the rule's first line in its .dl file
    text: str
    head: Atom
    body: tuple[Literal, ...]


_OPS: dict[type[ast.cmpop], str] = {
    ast.Lt: "<",
    ast.LtE: "<=",
    ast.Gt: ">",
    ast.GtE: ">=",
    ast.Eq: "==",
    ast.NotEq: "!=",
}


def split_statements(text: str) -> list[tuple[int, str]]:
    """(line, statement) pairs: `#` lines are comments, indented lines continue a rule."""
    statements: list[tuple[int, str]] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if raw[:1].isspace() and statements:
            line, previous = statements[-1]
            statements[-1] = (line, f"{previous} {stripped}")
        else:
            statements.append((number, stripped))
    return statements


class _Located:
    """Formats errors as `pack <name>, <file> line <n>: problem (rule text)`."""

    def __init__(self, pack: str, where: str, line: int, text: str) -> None:
        self.prefix = f"pack {pack}, {where} line {line}"
        self.text = text

    def error(self, problem: str) -> RuleError:
        return RuleError(f"{self.prefix}: {problem} in: {self.text}")


def _term(node: ast.expr, at: _Located) -> Term:
    if isinstance(node, ast.Name):
        if not _VARIABLE.fullmatch(node.id):
            raise at.error(f"{node.id!r} is neither a Variable (capitalised) nor a quoted constant")
        return Var(node.id)
    if isinstance(node, ast.Constant) and isinstance(node.value, int | str):
        value: int | str = node.value
        if not isinstance(value, bool):  # True/False are ints to Python, not fact constants
            return value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        inner = node.operand
        if isinstance(inner, ast.Constant) and type(inner.value) is int:
            return -inner.value
    raise at.error(f"argument {ast.unparse(node)!r} must be a Variable, an int or a string")


def _atom(node: ast.expr, at: _Located, *, negated: bool = False) -> Atom:
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)) or node.keywords:
        raise at.error(f"{ast.unparse(node)!r} is not a literal pred(Arg, ...)")
    if not _PREDICATE.fullmatch(node.func.id):
        raise at.error(f"predicate {node.func.id!r} must be lower_case letters, digits and _")
    if not node.args:
        raise at.error(f"{node.func.id}() has no arguments (zero-arity predicates unsupported)")
    return Atom(node.func.id, tuple(_term(a, at) for a in node.args), negated)


def _body_literal(node: ast.expr, at: _Located) -> Literal:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Invert):
        return _atom(node.operand, at, negated=True)
    if isinstance(node, ast.Compare):
        if len(node.ops) != 1 or type(node.ops[0]) not in _OPS:
            raise at.error(f"comparison {ast.unparse(node)!r} must be one of < <= > >= == !=")
        lhs, rhs = _term(node.left, at), _term(node.comparators[0], at)
        if not (isinstance(lhs, Var) or isinstance(rhs, Var)):
            raise at.error(f"comparison {ast.unparse(node)!r} compares two constants")
        return Comparison(_OPS[type(node.ops[0])], lhs, rhs)
    return _atom(node, at)


def _flatten_and(node: ast.expr) -> list[ast.expr]:
    """The conjuncts of `a & b & ...`, left to right, without recursing (a body of a few
    thousand literals is a left-leaning tree that deep)."""
    out: list[ast.expr] = []
    stack = [node]
    while stack:
        top = stack.pop()
        if isinstance(top, ast.BinOp) and isinstance(top.op, ast.BitAnd):
            stack += [top.right, top.left]
        else:
            out.append(top)
    return out


def parse_rule(pack: str, where: str, line: int, text: str) -> ParsedRule:
    at = _Located(pack, where, line, text)
    try:
        # parse only: ast.parse compiles to a syntax tree (PyCF_ONLY_AST), never to code
        tree = ast.parse(text, mode="eval").body
    except SyntaxError as err:
        raise at.error(f"syntax error ({err.msg})") from err
    except (RecursionError, MemoryError) as err:  # CPython's parser gives up on deep nesting
        at.text = text[:200] + ("..." if len(text) > 200 else "")
        raise at.error("nested too deeply to parse") from err
    if not (isinstance(tree, ast.Compare) and len(tree.ops) == 1):
        raise at.error("a rule must read head(...) <= body")
    if not isinstance(tree.ops[0], ast.LtE):
        raise at.error("a rule must read head(...) <= body")
    head = _atom(tree.left, at)
    body = tuple(_body_literal(n, at) for n in _flatten_and(tree.comparators[0]))
    return ParsedRule(line, text, head, body)


def parse_program(pack: str, where: str, text: str) -> list[ParsedRule]:
    _refuse_comments_inside_rules(pack, where, text)
    return [parse_rule(pack, where, line, stmt) for line, stmt in split_statements(text)]


def _refuse_comments_inside_rules(pack: str, where: str, text: str) -> None:
    """A `#` line with an indented line after it that continues the rule above. The splitter
    drops the comment, so what is parsed is not what the text says to another reader: a
    string constant opened before it and closed after it reads, to Python, as code on the
    comment line (issue 13, item 1: a pack that ran a shell command under the old loader)."""
    comment: tuple[int, str] | None = None
    in_rule = False
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if in_rule and comment is None:
                comment = (number, stripped)
            continue
        if raw[:1].isspace() and in_rule and comment is not None:
            at = _Located(pack, where, comment[0], comment[1][:200])
            raise at.error(
                f"a comment line inside a rule (the rule goes on at line {number}); "
                "put comments between rules"
            )
        in_rule, comment = True, None


def render_program(rules: Sequence[ParsedRule]) -> str:
    """The rules written back from their parse, one per line (`RulePack.program`).

    pyDatalog never sees text at all: datalog.engine parses this again with `parse_program`
    and builds its clauses from the parse tree. The text is what other readers get (the
    clingo cross-check in bench/, reports): what the statement splitter hid (a `#` line
    inside a string that closes on the next line) is gone, every name is a plain identifier
    and every constant an int or a `repr` string."""
    return "".join(f"{_show(rule.head)} <= {' & '.join(map(_show, rule.body))}\n" for rule in rules)


# --- the checks -------------------------------------------------------------------------


def _check_bindings(rule: ParsedRule, at: _Located) -> None:
    """Negated literals and comparisons see only variables bound by earlier positive ones."""
    bound: set[str] = set()
    for literal in rule.body:
        if isinstance(literal, Atom) and not literal.negated:
            bound.update(literal.variables())
            continue
        unbound = [v for v in literal.variables() if v not in bound]
        if unbound:
            kind = "negated literal" if isinstance(literal, Atom) else "comparison"
            raise at.error(
                f"variable {unbound[0]} in {kind} {_show(literal)} is not bound by an earlier "
                "positive literal (pyDatalog would silently return nothing)"
            )
    missing = [v for v in rule.head.variables() if v not in bound]
    if missing:
        raise at.error(f"head variable {missing[0]} is not bound by a positive body literal")


def _check_underscore(rule: ParsedRule, at: _Located) -> None:
    uses = [v for lit in (rule.head, *rule.body) for v in lit.variables() if v.startswith("_")]
    if uses:
        raise at.error(
            f"variable {uses[0]} starts with `_`: in pyDatalog `_` is one ordinary variable "
            "shared by the whole rule, not an anonymous one; name each variable"
        )


def _show(literal: Literal) -> str:
    def t(x: Term) -> str:
        return x.name if isinstance(x, Var) else repr(x)

    if isinstance(literal, Comparison):
        return f"({t(literal.lhs)} {literal.op} {t(literal.rhs)})"
    sign = "~" if literal.negated else ""
    return f"{sign}{literal.pred}({', '.join(t(a) for a in literal.args)})"


def _check_predicates(
    rule: ParsedRule,
    at: _Located,
    signals: Mapping[str, Sequence[str]],
    requires: set[str],
    arities: dict[str, int],
) -> None:
    if rule.head.pred in signals:
        raise at.error(f"head {rule.head.pred} redefines a signal predicate")
    derived = set(arities) - set(signals)
    for atom in (rule.head, *(b for b in rule.body if isinstance(b, Atom))):
        expected = len(signals[atom.pred]) if atom.pred in signals else arities.get(atom.pred)
        if expected is not None and expected != atom.arity:
            raise at.error(f"{atom.pred} takes {expected} arguments, used with {atom.arity}")
        if atom is rule.head:
            continue
        if atom.pred in signals:
            if atom.pred not in requires:
                raise at.error(f"signal {atom.pred} is used but not declared in `requires`")
        elif atom.pred not in derived:
            raise at.error(
                f"predicate {atom.pred} is neither a declared signal nor derived in the pack"
            )


def _frame_level(pred: str, signals: Mapping[str, Sequence[str]], frame_preds: set[str]) -> bool:
    if pred in signals:
        args = signals[pred]
        return bool(args) and args[0] == FRAME_ARG
    return pred in frame_preds


def _derived_frame_preds(
    rules: Sequence[ParsedRule], signals: Mapping[str, Sequence[str]]
) -> set[str]:
    """Derived predicates whose first argument is a frame (fixpoint over the rules)."""
    frame_preds: set[str] = set()
    changed = True
    while changed:
        changed = False
        for rule in rules:
            if rule.head.pred in frame_preds:
                continue
            if any(
                isinstance(b, Atom) and _frame_level(b.pred, signals, frame_preds)
                for b in rule.body
            ):
                frame_preds.add(rule.head.pred)
                changed = True
    return frame_preds


def _check_window_safe(
    rule: ParsedRule, at: _Located, signals: Mapping[str, Sequence[str]], frame_preds: set[str]
) -> None:
    """Frame-level literals share the head's frame variable, so windows can be split by F."""
    frame_atoms = [
        b for b in rule.body if isinstance(b, Atom) and _frame_level(b.pred, signals, frame_preds)
    ]
    if not frame_atoms:
        return
    head_frame = rule.head.args[0]
    for atom in frame_atoms:
        if not isinstance(atom.args[0], Var) or atom.args[0] != head_frame:
            raise at.error(
                f"{_show(atom)} does not share the head's frame variable as its first argument "
                "(rules must be frame-local so knowledge bases can be split into windows)"
            )


def _check_stratified(pack: str, where: str, rules: Sequence[ParsedRule]) -> None:
    """No cycle through negation: a negative edge inside a strongly connected component."""
    edges: dict[str, set[tuple[str, bool]]] = {}
    for rule in rules:
        for b in rule.body:
            if isinstance(b, Atom):
                edges.setdefault(rule.head.pred, set()).add((b.pred, b.negated))
    component = _components({h: {t for t, _neg in out} for h, out in edges.items()})
    for rule in rules:
        for b in rule.body:
            if isinstance(b, Atom) and b.negated:
                same = component.get(b.pred) == component.get(rule.head.pred)
                if same and b.pred in component:
                    at = _Located(pack, where, rule.line, rule.text)
                    raise at.error(
                        f"negation ~{b.pred} is part of a recursive cycle with {rule.head.pred} "
                        "(not stratified; pyDatalog would loop for ever)"
                    )


def _components(graph: Mapping[str, set[str]]) -> dict[str, int]:
    """Tarjan's strongly connected components: node -> component number."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    result: dict[str, int] = {}
    counter = [0]

    def visit(node: str) -> None:
        index[node] = low[node] = counter[0]
        counter[0] += 1
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            while True:
                member = stack.pop()
                on_stack.discard(member)
                result[member] = index[node]
                if member == node:
                    break

    nodes = set(graph) | {n for out in graph.values() for n in out}
    for node in sorted(nodes):
        if node not in index:
            visit(node)
    return result


def strata(rules: Sequence[ParsedRule]) -> list[tuple[str, ...]]:
    """Derived predicates in evaluation order: each stage reads only earlier stages and itself.

    A stage is every strongly connected component at one depth of the dependency graph, so a
    recursive component stays inside one stage and a stratified negation always points at an
    earlier stage. The engine answers a stage completely, then serves it as plain facts to the
    stages above (pyDatalog tables a negation with bound arguments once per binding, through
    all the rules below it; a fact lookup is several times cheaper)."""
    heads = {rule.head.pred for rule in rules}
    graph: dict[str, set[str]] = {h: set() for h in heads}
    for rule in rules:
        graph[rule.head.pred].update(
            b.pred for b in rule.body if isinstance(b, Atom) and b.pred in heads
        )
    component = _components(graph)
    depth = dict.fromkeys(heads, 0)
    for _round in range(len(heads) + 1):  # longest path in the condensation: at most |heads|
        changed = False
        for head in sorted(heads):
            new = max(
                (depth[d] + (component[d] != component[head]) for d in graph[head]), default=0
            )
            if new > depth[head]:
                depth[head], changed = new, True
        if not changed:
            break
    levels = sorted(set(depth.values()))
    return [tuple(sorted(h for h in heads if depth[h] == level)) for level in levels]


def lint_program(
    pack: str,
    where: str,
    rules: Sequence[ParsedRule],
    signals: Mapping[str, Sequence[str]],
    requires: set[str],
) -> dict[str, int]:
    """Check every rule; return derived predicate -> arity. Raises RuleError on the first fault."""
    arities: dict[str, int] = {}
    for rule in rules:
        at = _Located(pack, where, rule.line, rule.text)
        known = arities.get(rule.head.pred)
        if known is not None and known != rule.head.arity:
            raise at.error(f"{rule.head.pred} is derived with {known} and {rule.head.arity} args")
        arities[rule.head.pred] = rule.head.arity
    frame_preds = _derived_frame_preds(rules, signals)
    for rule in rules:
        at = _Located(pack, where, rule.line, rule.text)
        _check_underscore(rule, at)
        _check_bindings(rule, at)
        _check_predicates(rule, at, signals, requires, arities)
        _check_window_safe(rule, at, signals, frame_preds)
    _check_stratified(pack, where, rules)
    return arities
