"""One ``--set`` grammar: bench, sweep and train read the same text the same way."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from masenv.simulator.validation import OptionError
from train.bench.cli import config_from_args as bench_config
from train.cli import build_parser
from train.cli import main as cli_main
from train.common.overrides import format_value, parse_value, parse_values
from train.learn.config import config_from_args as train_config
from train.learn.config import parse_override
from train.sweep.command import config_from_args as sweep_config

#: (text, value): every spelling the README documents, and the bare-text fallback.
KNOWN = [
    ("0.02", 0.02),
    ("-1e-4", -1e-4),
    ("3", 3),
    ("true", True),
    ("false", False),
    ("null", None),
    ('"measured"', "measured"),
    ("'measured'", "measured"),
    ("measured", "measured"),
    ("best-tv", "best-tv"),
    ("[32, 32]", [32, 32]),
    ("(8, 8, 4, 2)", (8, 8, 4, 2)),
    ("(0.5,)", (0.5,)),
    ('{"backlash_compensation": false}', {"backlash_compensation": False}),
    ("inf", "inf"),  # not a literal: the text itself
]
#: Python spellings of true, false and none: refused wherever they appear.
REFUSED = ["True", "False", "None", '{"backlash_compensation": False}', "(1, True)"]


@pytest.mark.parametrize(("text", "value"), KNOWN)
def test_values_known_answers(text: str, value: Any) -> None:
    got = parse_value(text, "pid.x")
    assert got == value
    assert type(got) is type(value)


@pytest.mark.parametrize("text", REFUSED)
def test_python_spellings_are_named_errors(text: str) -> None:
    with pytest.raises(OptionError) as info:
        parse_value(text, "pid.backlash_compensation")
    assert info.value.option == "--set"
    assert str(info.value).startswith("--set pid.backlash_compensation: write ")


@pytest.mark.parametrize("text", ["", "  ", "(1, 2", "'open", "[1]]"])
def test_empty_and_unbalanced_values_are_named_errors(text: str) -> None:
    with pytest.raises(OptionError, match=r"^--set atcbaic\.iota: "):
        parse_value(text, "atcbaic.iota")


@pytest.mark.parametrize("value", [v for _, v in KNOWN] + [(True, None), 1.1e-17])
def test_format_value_round_trips(value: Any) -> None:
    assert parse_value(format_value(value)) == value


def _parse(argv: list[str]) -> Any:
    return build_parser().parse_args(argv)


def _three_commands(text: str, tmp_path: Path) -> tuple[Any, Any, Any]:
    """The value ``text`` becomes in bench, sweep (one value) and train."""
    given = ["--controllers", "pid", "--set", f"pid.t_f={text}", "--out"]
    bench = bench_config(_parse(["bench", *given, str(tmp_path / "b")]))
    sweep, _ = sweep_config(
        _parse(["sweep", "--engine", "local", *given, str(tmp_path / "s")])
    )
    (axis,) = sweep.axes
    (swept,) = axis.values
    _, trained = parse_override(f"ppo.target_kl={text}")
    return bench.controller_options["pid"]["t_f"], swept, trained


@pytest.mark.parametrize(
    "text",
    ["true", "false", "null", "0.05", "'zero'", "zero", "[1, 2]", '{"a": 1}'],
)
def test_bench_sweep_and_train_read_the_same_value(text: str, tmp_path: Path) -> None:
    bench, sweep, train = _three_commands(text, tmp_path)
    assert bench == sweep == train == parse_value(text)
    assert type(bench) is type(sweep) is type(train)


@pytest.mark.parametrize("text", ["True", "False", "None"])
def test_every_command_refuses_python_booleans(
    text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Regression: bench and sweep read ``True`` as a boolean and ``true`` as the
    text "true"; train read both as a boolean."""
    given = ["--controllers", "pid", "--set", f"pid.backlash_compensation={text}"]
    argvs = [
        ["bench", *given],
        ["sweep", "--engine", "local", *given],
        ["train", "ppo", "--engine", "sb3", "--set", f"tensorboard={text}"],
    ]
    for argv in argvs:
        out = tmp_path / argv[0]
        assert cli_main([*argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "--set " in err
        assert "backlash_compensation" in err or "tensorboard" in err
        assert f"not {text}" in err
        assert not out.exists()


def test_train_reads_true_as_a_boolean(tmp_path: Path) -> None:
    args = _parse(["train", "ppo", "--set", "tensorboard=false", "--out", "x"])
    assert train_config(args).tensorboard is False
    args = _parse(["train", "ppo", "--set", "tensorboard=true", "--out", "x"])
    assert train_config(args).tensorboard is True


def test_sweep_lists_split_only_at_top_level_commas() -> None:
    assert parse_values("true,false") == (True, False)
    assert parse_values("(8,8,4,2),(4,4,2,1)") == ((8, 8, 4, 2), (4, 4, 2, 1))
    assert parse_values("'a,b',c") == ("a,b", "c")
    with pytest.raises(OptionError, match="write true"):
        parse_values("True,False", "--set pid.backlash_compensation")


#: Values no command may answer with a traceback (each was one, or a message that
#: named neither ``--set`` nor the key): a set holding an object, a set holding a
#: list, a range too long to count, an object keyed by a list, an integer beyond
#: the float range.
MALFORMED = [
    "{{}}",
    "{1,[2]}",
    "range(99999999999999999999999)",
    "{[1]: 2}",
    "1" + "0" * 400,
]
#: (command argv before ``--set``, the key set): one per command.
COMMANDS = [
    (["bench", "--controllers", "pid"], "pid.kp"),
    (["sweep", "--engine", "local", "--dry-run", "--controllers", "pid"], "pid.kp"),
    (["train", "ppo", "--engine", "sb3"], "ppo.gamma"),
]


@pytest.mark.parametrize("text", MALFORMED)
@pytest.mark.parametrize(("argv", "key"), COMMANDS, ids=["bench", "sweep", "train"])
def test_malformed_values_are_named_errors_in_every_command(
    argv: list[str],
    key: str,
    text: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Regression: TypeError / OverflowError tracebacks (exit 1), or exit 2 with a
    message naming neither ``--set`` nor the key."""
    out = tmp_path / "out"
    assert cli_main([*argv, "--set", f"{key}={text}", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"masenv {argv[0]}: error: --set {key}: ")
    assert "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{1, 2}", "is a set"),
        ("[{1}]", "is a set"),
        ("{(1, [2]): 3}", "an object key must be"),
        ("-1" + "0" * 400, "beyond the float range"),
        ("linspace(0, 1, 3)", "only masenv sweep reads"),
    ],
)
def test_parse_value_refuses_what_no_field_can_hold(text: str, message: str) -> None:
    with pytest.raises(OptionError, match=rf"^--set pid\.kp: .*{message}"):
        parse_value(text, "pid.kp")


@pytest.mark.parametrize(
    "text",
    [
        "range(99999999999999999999999)",
        "range(-99999999999999999999999, 0)",
        "linspace(0, 1" + "0" * 400 + ", 3)",
        "geomspace(1, 1" + "0" * 400 + ", 3)",
    ],
)
def test_sweep_ranges_beyond_the_machine_integers_are_named_errors(text: str) -> None:
    with pytest.raises(OptionError, match=r"^--set pid\.kp: "):
        parse_values(text, "--set pid.kp")


def test_objects_with_nested_values_still_parse() -> None:
    assert parse_value("{1: {2: 3}}") == {1: {2: 3}}
    assert parse_value("[{}]") == [{}]
    assert parse_value("{(1, 2): 3}") == {(1, 2): 3}
    assert parse_values("range(2, 5)") == (2, 3, 4)
