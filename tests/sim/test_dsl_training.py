"""`tnr train deepvo | place-classifier` read their --field overrides into the trainers' Args."""
from pathlib import Path

import pytest

from models import train_deepvo, train_place_classifier
from nav.errors import ConfigError
from sim.dsl_training import CACHE, _args_from_cli


def test_overrides_are_typed_like_the_defaults():
    args, cache = _args_from_cli(train_deepvo.Args, ["--steps", "12", "--strides", "1,2", "--lr", "0.001",
                                                     "--flip", "false", "--out", "none"], "tnr train deepvo")
    assert (args.steps, args.strides, args.lr, args.flip, args.out) == (12, (1, 2), 0.001, False, None)
    assert cache == CACHE
    args, cache = _args_from_cli(train_place_classifier.Args, ["--cache", "/tmp/x"], "tnr train place-classifier")
    assert args == train_place_classifier.Args() and cache == Path("/tmp/x")


@pytest.mark.parametrize("argv, said", [(["--steps", "abc"], "--steps 'abc': give int like the default 3000"),
                                        (["--strides", "1,x"], "--strides '1,x': give comma-separated ints")])
def test_a_malformed_override_is_a_usage_error_naming_the_flag(argv, said, capsys):
    with pytest.raises(SystemExit) as exc:
        _args_from_cli(train_deepvo.Args, argv, "tnr train deepvo")
    assert exc.value.code == 2 and said in capsys.readouterr().err


def test_a_bad_stride_is_refused_before_any_recording():
    with pytest.raises(ConfigError, match="strides"):
        _args_from_cli(train_deepvo.Args, ["--strides", "0"], "tnr train deepvo")
