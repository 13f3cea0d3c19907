"""``LOG@START:END`` arguments: a bad window on an existing file is a window error."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.logs import LogError
from app.logs.selection import load_log_argument, parse_log_argument

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"
MECH = str(DATA / "ardupilot-copter-mechanical_fail.log")


@pytest.mark.parametrize("window", ["-5:10", "abc", "1.2.3:5", "5", "nan:10", ""])
def test_bad_window_on_an_existing_file_names_the_window(window: str) -> None:
    with pytest.raises(LogError) as info:
        parse_log_argument(f"{MECH}@{window}")
    msg = str(info.value)
    assert f"bad time window '{window}'" in msg
    assert "use LOG@START:END in seconds, START >= 0" in msg
    assert msg.startswith(MECH) and "no such file" not in msg


def test_good_windows_still_parse() -> None:
    assert parse_log_argument(f"{MECH}@0:70") == (MECH, 0.0, 70.0)
    assert parse_log_argument(f"{MECH}@70:") == (MECH, 70.0, None)
    assert parse_log_argument(f"{MECH}@:12.5") == (MECH, None, 12.5)
    assert parse_log_argument(MECH) == (MECH, None, None)
    with pytest.raises(LogError, match="end must be after its start"):
        parse_log_argument(f"{MECH}@10:5")


def test_file_named_with_at_is_taken_as_is(tmp_path: Path) -> None:
    odd = tmp_path / "flight@abc"
    odd.write_text("x")
    assert parse_log_argument(str(odd)) == (str(odd), None, None)


def test_missing_file_with_bad_window_is_still_missing(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no such file"):
        load_log_argument(f"{tmp_path / 'nope.log'}@abc")
