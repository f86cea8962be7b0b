"""analysis/store.py: a store is opened to be read, and never written by doing so."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from analysis.__main__ import main as analysis_main
from analysis.load import load_study
from tests.analysis.public import digest, public_run, sweep_parent


def written(path: Path, content: bytes) -> Path:
    path.write_bytes(content)
    return path


def foreign_database(path: Path) -> Path:
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE notes (text)")
    return path


CASES = {
    "missing": (lambda d: d / "typo" / "mlflow.db", "sqlite:///{}", "the file does not exist"),
    "empty": (lambda d: written(d / "e.db", b""), "sqlite:///{}", "the file is empty"),
    "text": (lambda d: written(d / "t.db", b"a\n"), "sqlite:///{}", "is not a SQLite database"),
    "foreign": (lambda d: foreign_database(d / "f.db"), "sqlite:///{}", "has no MLflow tables"),
    "plain path": (lambda d: d / "e.db", "{}", "is not a tracking URI: give sqlite:///"),
    "bad scheme": (lambda d: d / "e.db", "sqlte:///{}", "schemes read: sqlite, postgresql"),
    "no folder": (lambda d: d / "mlruns", "file://{}", "is not an mlruns folder"),
}


@pytest.mark.parametrize("case", CASES)
def test_a_store_that_is_not_one_gets_one_line_and_is_left_untouched(case, store, tmp_path, capsys):
    make, uri, says = CASES[case]
    (tmp_path / "e.db").write_bytes(b"")
    path = make(tmp_path)
    before = digest(path)
    with pytest.raises(SystemExit) as stop:
        analysis_main(["grid", "--out", str(tmp_path / "out"), "--tracking-uri", uri.format(path), "--no-log"])
    assert says in str(stop.value) and "\n" not in str(stop.value), stop.value
    assert stop.value.code != 0 and digest(path) == before and not (tmp_path / "typo").exists()
    assert "Traceback" not in capsys.readouterr().err


def test_reading_a_store_leaves_it_byte_for_byte_and_a_quote_in_a_name_is_found(client, store, tmp_path):
    parent = sweep_parent(client, name="it's", params={"env.game": "Pong"})
    public_run(client, parent, "Pong", 0, [1.0, 2.0, 3.0])
    path = Path(store.removeprefix("sqlite:///"))
    before = digest(path)
    study = load_study("it's", store)
    assert study.name == "it's" and len(study.runs) == 1
    assert analysis_main(["it's", "--out", str(tmp_path / "out"), "--no-log", "--cache", str(tmp_path / "c")]) == 0
    assert digest(path) == before
    with pytest.raises(SystemExit, match="both ' and \""):
        load_study('it\'s "quoted"', store)
    with pytest.raises(SystemExit, match="^MLflow: Invalid clause") as stop:
        analysis_main(["it's", "--out", str(tmp_path / "out"), "--no-log", "--filter", "tags.seed ==="])
    assert "\n" not in str(stop.value) and digest(path) == before
