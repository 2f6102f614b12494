"""The URScript export: a small grammar of the program a UR controller is given (every line
parsed, every function a URScript built-in with valid arguments) and the UR5 limits."""

import math
import re

import numpy as np
import pytest

from cfrs.deploy import export
from cfrs.deploy import trajectory as tj
from cfrs.deploy.urscript import UR5_JOINT_SPEED, UrLimits, time_scale, urscript_program

TOKEN = re.compile(
    r"\s*(?:(?P<num>-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)|(?P<name>[A-Za-z_]\w*)|(?P<op>[()\[\],=:]))"
)
BUILTINS = {  # name: (least, most) positional arguments
    "set_tcp": (1, 1),
    "set_tool_digital_out": (2, 2),
    "movej": (1, 5),
    "servoj": (1, 6),
    "stopj": (1, 1),
}


def tokens(text):
    out, pos = [], 0
    while pos < len(text):
        m = TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise SyntaxError(f"bad character at {text[pos:]!r}")
        pos = m.end()
        kind = m.lastgroup
        out.append((kind, m.group(kind)))
    return out


class Parser:
    """call := NAME '(' [arg {',' arg}] ')'; arg := [NAME '='] expr;
    expr := number | True | False | list | 'p' list; list := '[' expr {',' expr} ']'."""

    def __init__(self, line):
        self.toks, self.i = tokens(line), 0

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else (None, None)

    def take(self, kind=None, value=None):
        tok = self.peek()
        if tok[0] is None or (kind and tok[0] != kind) or (value and tok[1] != value):
            raise SyntaxError(f"expected {value or kind}, got {tok}")
        self.i += 1
        return tok[1]

    def expr(self):
        kind, value = self.peek()
        if kind == "num":
            return float(self.take())
        if kind == "name" and value in ("True", "False"):
            return self.take() == "True"
        if kind == "name" and value == "p":
            self.take()
            return ("pose", self.list())
        return self.list()

    def list(self):
        self.take("op", "[")
        items = [self.expr()]
        while self.peek() == ("op", ","):
            self.take()
            items.append(self.expr())
        self.take("op", "]")
        return items

    def call(self):
        name = self.take("name")
        self.take("op", "(")
        args, kwargs = [], {}
        if self.peek() != ("op", ")"):
            while True:
                if self.peek()[0] == "name" and self.toks[self.i + 1] == ("op", "="):
                    key = self.take()
                    self.take()
                    kwargs[key] = self.expr()
                else:
                    if kwargs:
                        raise SyntaxError("positional argument after a keyword")
                    args.append(self.expr())
                if self.peek() != ("op", ","):
                    break
                self.take()
        self.take("op", ")")
        if self.i != len(self.toks):
            raise SyntaxError(f"trailing tokens {self.toks[self.i :]}")
        return name, args, kwargs


def parse_program(text):
    """The calls of a `def NAME(): ... end` program followed by `NAME()`."""
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    head = re.fullmatch(r"def ([A-Za-z_]\w*)\(\):", lines[0])
    assert head, lines[0]
    assert lines[-2] == "end" and lines[-1] == f"{head.group(1)}()"
    calls = []
    for line in lines[1:-2]:
        assert line.startswith("  "), f"body lines are indented: {line!r}"
        body = line.split("#", 1)[0].strip()
        calls.append(Parser(body).call())
    return calls


def check_calls(calls, limits, dt_sim):
    for name, args, kwargs in calls:
        assert name in BUILTINS, name
        least, most = BUILTINS[name]
        assert least <= len(args) + len(kwargs) <= most, (name, args, kwargs)
        if name in ("movej", "servoj"):
            q = args[0]
            assert len(q) == 6 and all(abs(v) <= 2 * math.pi for v in q)
        if name == "movej":
            assert 0 < kwargs["a"] <= limits.acceleration and 0 < kwargs["v"] <= limits.speed
        if name == "servoj":
            _, a, v, t, lookahead, gain = args
            assert t >= dt_sim - 1e-9 and 0.03 <= lookahead <= 0.2 and 100 <= gain <= 2000
    servo = [(np.array(a[0]), a[3]) for n, a, _ in calls if n == "servoj"]
    start = next(np.array(a[0]) for n, a, _ in calls if n == "movej")
    q = np.array([start] + [s[0] for s in servo])
    t = servo[0][1]
    v = np.diff(np.vstack([q[:1], q, q[-1:]]), axis=0) / t
    acc = np.diff(v, axis=0) / t
    return float(np.abs(v).max()), float(np.abs(acc).max()), len(servo)


@pytest.fixture(scope="module")
def full_task(tmp_path_factory):
    out = tmp_path_factory.mktemp("ur") / "full.json"
    export.export_main(export.ExportConfig(policy="scripted", env="full", seed=2, out=out))
    return tj.read_trajectory(out)


def test_program_parses_and_keeps_ur5_limits(full_task):
    limits = UrLimits()
    text = urscript_program(full_task, limits)
    calls = parse_program(text)
    speed, acceleration, n = check_calls(calls, limits, 0.04)
    assert n == len(full_task.data) - 1  # one servoj per recorded sample after the start
    # Rounding the targets to 1e-6 rad moves speeds by at most 2e-6 / t.
    assert speed <= limits.speed * (1 + 1e-4) + 1e-4 and speed <= UR5_JOINT_SPEED
    assert acceleration <= limits.acceleration * (1 + 1e-3) + 1e-2
    on = [a for n, a, _ in calls if n == "set_tool_digital_out"]
    assert on == [[0.0, False], [0.0, True], [0.0, False]]  # reset, claw opens, claw closes


def test_time_scale_is_the_least_that_fits():
    dt = 0.04
    q = np.zeros((20, 6))
    q[10:, 0] = 0.05  # one 0.05 rad jump: 1.25 rad/s, then back to rest within a step
    limits = UrLimits()
    s = time_scale(q, dt, limits)
    v_peak, a_peak = 0.05 / dt, 0.05 / dt / dt
    assert s == pytest.approx(max(v_peak / limits.speed, math.sqrt(a_peak / limits.acceleration)))
    assert time_scale(np.zeros((5, 6)), dt, limits) == pytest.approx(1.0)


def test_bad_limits_name_the_field():
    with pytest.raises(ValueError, match="speed"):
        UrLimits(speed=4.0)
    with pytest.raises(ValueError, match="acceleration"):
        UrLimits(acceleration=0.0)


def test_grammar_rejects_what_a_controller_would():
    with pytest.raises(SyntaxError):
        Parser("servoj([0, 1, 2, 3, 4, 5], t=0.04, 300)").call()
    with pytest.raises(SyntaxError):
        Parser("movej([0, 1, 2, 3, 4, 5]").call()
    with pytest.raises(SyntaxError):
        tokens("servoj({0})")
