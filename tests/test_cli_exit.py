"""The CLI's exit statuses other than 0 and 2 (issue 13 item 13): 1 with one line
``coavoid: internal error: ...`` for a bug (the traceback only with COAVOID_DEBUG=1), and
130 with ``coavoid: interrupted`` for Ctrl-C; nothing of the run is written in either case.
The fault is injected where the run happens (``Setup.run``), inside ``cli.main``."""

from __future__ import annotations

from pathlib import Path

import pytest

import coavoid.cli as cli
from coavoid.scenarios.build import Setup


class _Bug(RuntimeError):
    pass


def _raise(exc: BaseException):  # noqa: ANN202
    def f(*_a: object, **_k: object) -> None:
        raise exc
    return f


def _run(tmp_path: Path) -> list[str]:
    return ["run", "paper-dual-2dof", "--set", "duration=0.05", "--out", str(tmp_path / "o"),
            "--no-figures"]


def test_an_internal_error_exits_1_with_one_line(tmp_path: Path, monkeypatch, capsys
                                                 ) -> None:  # noqa: ANN001
    monkeypatch.delenv("COAVOID_DEBUG", raising=False)
    monkeypatch.setattr(Setup, "run", _raise(_Bug("the disk melted")))
    code = cli.main(_run(tmp_path))
    err = capsys.readouterr().err
    assert code == 1, err
    assert err == ("coavoid: internal error: _Bug: the disk melted "
                   "(set COAVOID_DEBUG=1 for the traceback)\n")
    assert not (tmp_path / "o").exists()


def test_an_internal_error_keeps_its_traceback_under_coavoid_debug(tmp_path: Path, monkeypatch
                                                                    ) -> None:  # noqa: ANN001
    monkeypatch.setenv("COAVOID_DEBUG", "1")
    monkeypatch.setattr(Setup, "run", _raise(_Bug("the disk melted")))
    with pytest.raises(_Bug, match="the disk melted"):
        cli.main(_run(tmp_path))


def test_ctrl_c_exits_130(tmp_path: Path, monkeypatch, capsys) -> None:  # noqa: ANN001
    monkeypatch.delenv("COAVOID_DEBUG", raising=False)
    monkeypatch.setattr(Setup, "run", _raise(KeyboardInterrupt()))
    code = cli.main(_run(tmp_path))
    err = capsys.readouterr().err
    assert code == 130, err
    assert err == "coavoid: interrupted\n"
    assert not (tmp_path / "o").exists()
