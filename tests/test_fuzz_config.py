"""Fuzzing the configuration loader: mutations of config/shimmy.yaml give a Config or one line.

Every generated file (fixed seeds: byte flips, truncations, deep nesting, aliases, type swaps, huge
numbers, unicode, the ROS section forms) goes through :func:`load_config`; it must return a valid
``Config`` or raise ``ConfigError`` whose message is one line naming the file. Any other exception
(``UnicodeDecodeError``, ``RecursionError``, ``TypeError``, ``ValueError`` of the 4300-digit
limit ...) fails the test. A sample goes through the ``shimmy`` command line (exit 2, one stderr
line) and through a node's ``--params-file`` start-up (rcl's own parser; exit 2, one line).

The default run (400 files, loaded once per module and shared by the tests; 4 ``--params-file``
start-ups, run concurrently) takes a few seconds; ``SHIMMY_FUZZ_LONG=1`` runs 20x as many files,
10x the command-line sample and 10 ``--params-file`` files (the 6 fixed ones and 4 generated).
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.params import Config, load_config, parse_set

pytestmark = pytest.mark.fuzz

ROOT = Path(__file__).resolve().parents[1]
BASE = (ROOT / "config" / "shimmy.yaml").read_bytes()
LONG = os.environ.get("SHIMMY_FUZZ_LONG", "") not in ("", "0")
N_FILES = 8000 if LONG else 400
SEED = 20261216

# --------------------------------------------------------------------------------------------
# mutations (each: rng, base bytes -> bytes)

_VALUE_LINES = [i for i, ln in enumerate(BASE.splitlines()) if b": " in ln and not ln.lstrip().startswith(b"#")]

_HUGE = [
    b"9" * 5000, b"-" + b"9" * 4301, b"0x" + b"f" * 3000, b"0o" + b"7" * 3000, b"0b" + b"1" * 5000,
    b"1" * 400, b"1e999999", b"-1e400", b"1" + b"0" * 330 + b".0", b"5e-324", b"2.2250738585072014e-308",
    b".nan", b"-.inf", b"190:20:30:" + b"59:" * 200 + b"1", b"1_000_000_000_000_000_000_000",
]
_TYPE_SWAPS = [
    b"null", b"~", b"true", b"[]", b"{}", b"[1, 2, 3, 4]", b"[true, true, true, true]", b"{a: 1}", b'"20.0"',
    b"2001-12-14", b"2001-13-45", b"2001-12-14t21:59:43.10-05:00", b"!!binary aGVsbG8=", b"!!binary ###",
    b"!!str 1", b"!!int abc", b"!!float x", b"!!python/object:os.system ls", b"!!set {a, b}", b"!!omap [a: 1]",
    b"&x 1", b"*nope", b"'unterminated", b'"\\x"', b"|\n  text", b">-", b"? complex", b"- a\n- b",
]
_UNICODE = [
    "\u00e9", "\u202e", "\ufeff", "\u0000", "\u0007", "\x85", "\u2028", "\U0001f697", "\ud7ff", "\uffff",
    "μ", "θ", "\t", "\r", "\r\n",
]


def _flip_bytes(rng: random.Random, b: bytes) -> bytes:
    a = bytearray(b)
    for _ in range(rng.randint(1, 8)):
        a[rng.randrange(len(a))] = rng.randrange(256)
    return bytes(a)


def _truncate(rng: random.Random, b: bytes) -> bytes:
    return b[: rng.randrange(len(b))]


def _replace_value(rng: random.Random, b: bytes, value: bytes) -> bytes:
    lines = b.splitlines()
    i = rng.choice(_VALUE_LINES) % len(lines)
    key, _, _rest = lines[i].partition(b": ")
    lines[i] = key + b": " + value
    return b"\n".join(lines) + b"\n"


def _huge_number(rng: random.Random, b: bytes) -> bytes:
    return _replace_value(rng, b, rng.choice(_HUGE))


def _type_swap(rng: random.Random, b: bytes) -> bytes:
    return _replace_value(rng, b, rng.choice(_TYPE_SWAPS))


def _deep_nesting(rng: random.Random, b: bytes) -> bytes:
    n = rng.choice([20, 33, 100, 499, 500, 1000, 5000])
    kind = rng.choice(["flow_list", "flow_map", "block_map", "unclosed"])
    if kind == "flow_list":
        value = b"[" * n + b"1" + b"]" * n
    elif kind == "flow_map":
        value = b"{a: " * n + b"1" + b"}" * n
    elif kind == "unclosed":
        value = b"[" * n
    else:
        return b + b"".join(b"  " * k + b"k%d:\n" % k for k in range(min(n, 2000))) + b"  " * min(n, 2000) + b"v: 1\n"
    return _replace_value(rng, b, value)


def _alias(rng: random.Random, b: bytes) -> bytes:
    kind = rng.randrange(5)
    if kind == 0:  # recursive list / map
        return _replace_value(rng, b, rng.choice([b"&a [*a]", b"&a {x: *a}", b"&a [1, [2, *a]]"]))
    if kind == 1:  # a section aliasing itself
        return b"wheel: &w\n  m_w: 30.0\n  again: *w\n"
    if kind == 2:  # billion laughs
        lines = [b"a0: &a0 {x: 1, y: 2}"]
        for k in range(1, 12):
            ref = b"*a%d" % (k - 1)
            lines.append(b"a%d: &a%d {" % (k, k) + b", ".join(b"k%d: %s" % (j, ref) for j in range(10)) + b"}")
        return b"\n".join(lines) + b"\n"
    if kind == 3:  # valid alias reuse
        return b"tyre: &t\n  mu: 0.5\nwheel:\n  C_w: 36.0\nsimulation:\n  speed: 20.0\n" + b"extra: *t\n"
    return _replace_value(rng, b, b"*undefined")


def _unicode(rng: random.Random, b: bytes) -> bytes:
    text = b.decode("utf-8", "replace")
    for _ in range(rng.randint(1, 4)):
        i = rng.randrange(len(text))
        text = text[:i] + rng.choice(_UNICODE) + text[i:]
    data = text.encode("utf-8", "surrogatepass")
    if rng.random() < 0.3:  # invalid UTF-8 sequences
        i = rng.randrange(len(data))
        data = data[:i] + rng.choice([b"\xff", b"\xc3", b"\xed\xa0\x80", b"\xf8\x88\x80\x80\x80", b"\x80"]) + data[i:]
    if rng.random() < 0.1:
        data = text.encode(rng.choice(["utf-16", "latin-1", "cp1252"]), "replace")
    return data


_ROS_FORMS = [
    b"chassis_sim:\n  ros__parameters: 5\n",
    b"chassis_sim:\n  ros__parameters: [1, 2]\n",
    b"chassis_sim:\n  ros__parameters:\n",
    b"chassis_sim:\n  ros__parameters: null\n",
    b"chassis_sim:\n  ros__parameters: 'text'\n",
    b"chassis_sim:\n  ros__parameters:\n    tyres:\n      mu: 0.4\n",
    b"chassis_sim:\n  ros__parameters:\n    wheels:\n      m_w: 20.0\n",
    b"chassis_sim:\n  ros__parameters:\n    nes_:\n      m_s: 2.0\n",
    b"chassis_sim:\n  ros__parameters:\n    simulaton:\n      speed: 10.0\n",
    b"chassis_sim:\n  ros__parameters:\n    tyre: 5\n",
    b"chassis_sim:\n  ros__parameters:\n    tyre:\n      mu: 0.4\n  extra: 1\n",
    b"chassis_sim:\n  ros__parameters: {}\nother: 3\n",
    b"chassis_sim:\n  ros__parameters: {}\nother:\n  x: 3\n",
    b"a:\n  ros__parameters: {tyre: {mu: 0.3}}\nb:\n  ros__parameters: {tyre: {mu: [1]}}\n",
    b"chassis_sim:\n  ros__parameters:\n    qos_overrides:\n      /clock:\n        publisher:\n          depth: 5\n",
]


def _ros_form(rng: random.Random, b: bytes) -> bytes:
    return rng.choice(_ROS_FORMS)


def _shuffle_lines(rng: random.Random, b: bytes) -> bytes:
    lines = b.splitlines()
    op = rng.randrange(4)
    i = rng.randrange(len(lines))
    if op == 0:
        del lines[i]
    elif op == 1:
        lines.insert(rng.randrange(len(lines)), lines[i])
    elif op == 2:
        lines[i] = b" " * rng.randint(1, 9) + lines[i]
    else:
        lines[i] = lines[i].lstrip()
    return b"\n".join(lines) + b"\n"


MUTATIONS: dict[str, Callable[[random.Random, bytes], bytes]] = {
    "flip": _flip_bytes, "truncate": _truncate, "deep": _deep_nesting, "alias": _alias, "type": _type_swap,
    "huge": _huge_number, "unicode": _unicode, "ros": _ros_form, "lines": _shuffle_lines,
}


def mutations(n: int, seed: int = SEED) -> list[tuple[str, bytes]]:
    rng = random.Random(seed)
    names = sorted(MUTATIONS)
    out = []
    for k in range(n):
        name = names[k % len(names)]
        data = BASE
        for _ in range(1 if rng.random() < 0.8 else 2):
            data = MUTATIONS[name](rng, data)
        out.append((name, data))
    return out


def _outcome(path: Path) -> Config | str:
    """load_config's result: the Config, or the ConfigError text (any other exception propagates)."""
    try:
        return load_config(path)
    except ConfigError as err:
        return str(err)


Outcomes = list[tuple[str, Path, bytes, Config | str | BaseException]]


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> Outcomes:
    """Every generated file written and loaded once for the module: (mutation, file, bytes, result),
    the result a Config, the ConfigError text, or the other exception (which the tests fail on)."""
    tmp = tmp_path_factory.mktemp("fuzz_config")
    out: Outcomes = []
    for k, (name, data) in enumerate(mutations(N_FILES)):
        f = tmp / f"m{k:05d}_{name}.yaml"
        f.write_bytes(data)
        try:
            result: Config | str | BaseException = _outcome(f)
        except Exception as err:  # noqa: BLE001 - reported by the test
            result = err
        out.append((name, f, data, result))
    return out


# --------------------------------------------------------------------------------------------
# tests


def test_every_mutation_gives_a_config_or_one_line(outcomes: Outcomes) -> None:
    counts: dict[str, list[int]] = {}
    for name, f, data, result in outcomes:
        if isinstance(result, BaseException):
            pytest.fail(f"{f.name}: {type(result).__name__}: {str(result)[:300]}\n--- file head:\n{data[:300]!r}")
        ok = isinstance(result, Config)
        counts.setdefault(name, [0, 0])[0 if ok else 1] += 1
        if isinstance(result, str):
            assert "\n" not in result and "\r" not in result, f"{f.name}: not one line: {result!r}"
            assert f.name in result, f"{f.name}: message does not name the file: {result}"
            assert len(result) < 600, result
    valid = sum(ok for ok, _ in counts.values())
    print(f"\nconfig fuzz (seed {SEED}): {len(outcomes)} files, {valid} valid, {len(outcomes) - valid} refused "
          f"with one line, 0 other exceptions; (valid, refused) per mutation: {counts}")
    # each mutation kind produced refusals (the generator works) and the whole set some configs
    assert all(refused > 0 for _ok, refused in counts.values()), counts
    assert valid > 0, counts


@pytest.mark.parametrize("text, fragment", [
    (b"wheel:\n  m_w: \xff\xfe 30\n", "line 2 (byte 14): not UTF-8"),
    (b"wheel:\n  m_w: " + b"9" * 5000 + b"\n", "line 2, column 8: cannot read the int"),
    (b"wheel:\n  m_w: 0x" + b"f" * 3000 + b"\n", "wheel.m_w: integer of 12000 bits"),
    (b"wheel:\n  m_w: 1" + b"0" * 400 + b"\n", "wheel.m_w: integer of 1329 bits is out of every range"),
    (b"wheel:\n  m_w: " + b"[" * 600 + b"]" * 600 + b"\n", "line 2, column 38: nesting deeper than 32 levels"),
    (b"wheel:\n  m_w: &a [*a]\n", "line 2, column 12: recursive alias *a"),
    (b"wheel: &w\n  m_w: *w\n", "line 2, column 8: recursive alias *w"),
    (b"wheel:\n  m_w: 2001-13-45\n", "cannot read the timestamp '2001-13-45'"),
    (b"chassis_sim:\n  ros__parameters: 5\n", "chassis_sim.ros__parameters must be a mapping"),
    (b"chassis_sim:\n  ros__parameters: [1, 2]\n", "chassis_sim.ros__parameters must be a mapping"),
    (b"chassis_sim:\n  ros__parameters:\n    tyres:\n      mu: 0.4\n", "unknown section 'tyres' of key 'tyres.mu' "
     "(did you mean 'tyre'?)"),
    (b"chassis_sim:\n  ros__parameters:\n    wheels:\n      m_w: 20\n", "(did you mean 'wheel'?)"),
    (b"chassis_sim:\n  ros__parameters: {}\nother: 3\n", "other: a ROS params file"),
    (b"wheel:\n\tm_w: 3\n", "line 2, column 1: "),
])
def test_malformed_files_name_file_place_and_problem(tmp_path: Path, text: bytes, fragment: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_bytes(text)
    with pytest.raises(ConfigError) as err:
        load_config(f)
    msg = str(err.value)
    assert msg.startswith(f"configuration file {f}: "), msg
    assert fragment in msg and "\n" not in msg, msg


def test_empty_ros_parameters_and_plain_alias_reuse_are_valid(tmp_path: Path) -> None:
    f = tmp_path / "ok.yaml"
    f.write_bytes(b"chassis_sim:\n  ros__parameters:\n")  # null: no parameters, the defaults
    assert isinstance(load_config(f), Config)
    f.write_bytes(b"chassis_sim:\n  ros__parameters:\n    publish_rate: 100\n    qos_overrides:\n"
                  b"      /clock: {publisher: {depth: 5}}\n    tyre: &t {mu: 0.4}\n")
    assert load_config(f).tyre.mu == 0.4


def test_set_values_are_parsed_safely() -> None:
    for value in ("[" * 2000, "&a [*a]", "9" * 5000, "2001-13-45", "\x00"):
        with pytest.raises(ConfigError) as err:
            load_config(None, parse_set([f"simulation.speed={value}"]))
        assert "\n" not in str(err.value) and "--set" in str(err.value)


CLI_SAMPLE = 12


def test_cli_sample_exits_2_with_one_line(outcomes: Outcomes, capsys: pytest.CaptureFixture[str]) -> None:
    """`shimmy config --config FILE` on refused mutations: status 2, exactly one stderr line."""
    from shimmy_ros.cli import main

    refused = [f for _name, f, _data, result in outcomes if isinstance(result, str)]
    rng = random.Random(SEED + 1)
    sample = rng.sample(refused, min(CLI_SAMPLE * (10 if LONG else 1), len(refused)))
    # in this process, each file through cli.main as `shimmy` runs it
    for f in sample:
        rc = main(["config", "--config", str(f)])
        err = capsys.readouterr().err
        assert rc == 2, (f, rc, err)
        assert err.count("\n") == 1 and err.startswith("shimmy config: error: configuration file "), (f, err)
    # and one real process, as a user runs it
    proc = subprocess.run([sys.executable, "-m", "shimmy_ros.cli", "config", "--config", str(sample[0])],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    with capsys.disabled():
        print(f"\nconfig fuzz, command line: {len(sample)} refused files, each exit 2 with one stderr line")


ROS_FORM_SAMPLE = [
    b"chassis_sim:\n  ros__parameters:\n    tyres:\n      mu: 0.4\n",
    b"chassis_sim:\n  ros__parameters: 5\n",
    b"chassis_sim:\n  ros__parameters:\n    wheel:\n      m_w: " + b"9" * 5000 + b"\n",
    b"chassis_sim:\n  ros__parameters:\n    wheel:\n      m_w: " + b"[" * 600 + b"]" * 600 + b"\n",
    b"chassis_sim:\n  ros__parameters:\n    wheel: &a\n      m_w: *a\n",
    b"chassis_sim:\n  ros__parameters:\n    wheel:\n      m_w: \xff\xfe\n",
]
ROS_FORM_CI = [0, 1, 2, 5]  # the CI run's sample: misspelled section, scalar, 5000 digits, not UTF-8


@pytest.mark.ros
def test_node_params_file_sample_exits_2_with_one_line(start_ros_python, tmp_path: Path) -> None:
    """The nodes read --params-file with rcl's parser: the same files stop them with status 2
    and one line on stderr, no traceback. The processes start concurrently (each refuses before
    it joins the ROS graph)."""
    files = ROS_FORM_SAMPLE + ([m for _n, m in mutations(60) if _n in ("ros", "deep")][:4] if LONG else [])
    if not LONG:  # one file per way the node meets it: rcl's structure, value and byte errors, our section check
        files = [files[i] for i in ROS_FORM_CI]
    procs = []
    for k, data in enumerate(files):
        f = tmp_path / f"p{k}.yaml"
        f.write_bytes(data)
        if isinstance(_outcome(f), Config):
            continue
        procs.append((f, start_ros_python(["-m", "shimmy_ros.nodes.chassis_sim", "--ros-args", "--params-file",
                                           str(f)], name=f"chassis_sim{k}")))
    assert len(procs) >= (len(ROS_FORM_SAMPLE) if LONG else len(ROS_FORM_CI))
    for f, proc in procs:
        rc = proc.wait(120)
        out = proc.output()
        assert rc == 2, (f.name, rc, out)
        lines = [ln for ln in out.splitlines() if ln.strip() and not ln.startswith("$ ")]  # "$ cmd": the log's
        assert len(lines) == 1 and lines[0].startswith("chassis_sim: error: "), (f.name, out)
    print(f"\nconfig fuzz, chassis_sim --params-file: {len(procs)} refused files, each exit 2 with one line")


def test_experiment_file_mutations_give_an_experiment_or_one_line(tmp_path: Path) -> None:
    """config/experiment.yaml through analysis.experiment.load_experiment: same holes, same rule."""
    from shimmy_ros.analysis.errors import AnalysisError
    from shimmy_ros.analysis.experiment import load_experiment

    base = (ROOT / "config" / "experiment.yaml").read_bytes()
    fixed = [b"experiments:\n  a: &a {speeds: *a}\n", b"experiments: \xff\n",
             b"experiments:\n  a:\n    speeds: [" + b"9" * 5000 + b"]\n", b"experiments: " + b"[" * 1000 + b"\n"]
    rng = random.Random(SEED + 2)
    files = fixed + [MUTATIONS[rng.choice(sorted(MUTATIONS))](rng, base) for _ in range(400 if LONG else 60)]
    refused = 0
    for k, data in enumerate(files):
        f = tmp_path / f"e{k:04d}.yaml"
        f.write_bytes(data)
        try:
            load_experiment(f)
        except AnalysisError as err:
            refused += 1
            assert "\n" not in str(err) and f.name in str(err), str(err)
        except Exception as err:  # noqa: BLE001 - the point of the test
            pytest.fail(f"{f.name}: {type(err).__name__}: {str(err)[:300]}")
    assert refused >= len(fixed)
