"""What every ``flymimic`` command's error looks like (see flymimic.common.cli)."""

import re


def assert_one_line_error(capsys, prog: str, match: str) -> str:
    """What was printed on stderr since the last read is one line ``PROG: error: ...``, with no
    traceback, in which ``match`` (a regex, as ``pytest.raises(match=...)``) is found."""
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(f"{prog}: error: "), err
    assert re.search(match, err), (match, err)
    assert "Traceback" not in err
    return err
