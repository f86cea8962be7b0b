"""Opening a tracking store to read it, and never writing it by doing so.

MLflow's own client creates what it opens: a SQLite path that does not exist becomes a new store, an
empty or foreign database gets MLflow's tables, an older schema is migrated, a folder becomes an
`mlruns` tree. A typo in `--tracking-uri` would then read as "no sweep" and leave a store behind. So
`open_store` first checks, read-only, that the URI names an MLflow store at this MLflow's schema,
and otherwise stops with one line that says what it found instead.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from urllib.parse import unquote, urlsplit

from mlflow import MlflowClient

from curiosity.process import redact
from curiosity.schema import TrackingConfig, tracking_uri

DATABASES = ("sqlite", "postgresql", "mysql", "mssql")  # MLflow's SQLAlchemy dialects (each may name a +driver)
SCHEMES = (*DATABASES, "http", "https", "file", "databricks")
SQLITE_HEADER = b"SQLite format 3\x00"
CHECK_TABLES = "SELECT name FROM sqlite_master WHERE type = 'table'"
SCHEMA_SQL = "SELECT version_num FROM alembic_version"
DEFAULT_SQL = "SELECT 1 FROM experiments WHERE experiment_id = 0"


class NotAStore(SystemExit):
    """The URI names no MLflow store that can be read as it is: the message says what it names instead."""


def open_store(uri: str | None) -> MlflowClient:
    """A client on `uri` (default: $MLFLOW_TRACKING_URI, else ./mlflow.db), once it is known that
    opening it writes nothing."""
    uri = uri or tracking_uri(TrackingConfig())
    shown = redact(uri)
    scheme = urlsplit(uri).scheme.split("+")[0].lower()
    if scheme not in SCHEMES:
        path = Path(uri).expanduser()
        hint = f"sqlite:///{path.resolve()}" if path.is_file() else "sqlite:///<path to mlflow.db>"
        raise NotAStore(
            f"{shown!r} is not a tracking URI: give {hint} (a SQLite store), "
            f"http(s)://<host>:<port> (a server), postgresql://... (a database) or file://<folder> (an mlruns "
            f"folder); schemes read: {', '.join(SCHEMES)}"
        )
    if scheme == "sqlite":
        _check_sqlite(uri, shown)
    elif scheme in DATABASES:
        _check_database(uri, shown)
    elif scheme == "file":
        folder = Path(unquote(urlsplit(uri).path))
        if not (folder / "0" / "meta.yaml").is_file():
            raise NotAStore(f"no MLflow store at {shown}: {folder} is not an mlruns folder (no 0/meta.yaml)")
    return MlflowClient(uri)


def _check_sqlite(uri: str, shown: str) -> None:
    path = Path(uri.split(":///", 1)[1].split("?", 1)[0]) if ":///" in uri else None
    if path is None or not str(path) or str(path) == ":memory:":
        raise NotAStore(f"tracking URI {shown!r} names no SQLite file: give sqlite:///<path to mlflow.db>")
    if not path.exists():
        raise NotAStore(f"no MLflow store at {path}: the file does not exist (check --tracking-uri, or run from "
                        "the folder you trained in)")  # fmt: skip
    if not path.is_file():
        raise NotAStore(f"no MLflow store at {path}: it is a folder, not a SQLite file")
    with path.open("rb") as f:
        header = f.read(len(SQLITE_HEADER))
    if not header:
        raise NotAStore(f"no MLflow store at {path}: the file is empty")
    if header != SQLITE_HEADER:
        raise NotAStore(f"no MLflow store at {path}: the file is not a SQLite database")
    try:
        with sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True) as db:
            tables = {name for (name,) in db.execute(CHECK_TABLES)}
            version = db.execute(SCHEMA_SQL).fetchone() if "alembic_version" in tables else None
            default = db.execute(DEFAULT_SQL).fetchone() if "experiments" in tables else None
    except sqlite3.Error as err:
        raise NotAStore(f"no MLflow store at {path}: SQLite cannot read it ({err})") from None
    _check_schema(str(path), tables, version[0] if version else None, default is not None)


def _check_database(uri: str, shown: str) -> None:
    import sqlalchemy

    engine = sqlalchemy.create_engine(uri)
    try:
        with engine.connect() as db:
            tables = set(sqlalchemy.inspect(db).get_table_names()) & {"alembic_version", "experiments", "runs"}
            version = db.execute(sqlalchemy.text(SCHEMA_SQL)).scalar() if "alembic_version" in tables else None
            default = db.execute(sqlalchemy.text(DEFAULT_SQL)).scalar() if "experiments" in tables else None
    except sqlalchemy.exc.SQLAlchemyError as err:
        first = str(getattr(err, "orig", None) or err).strip().splitlines()[0]
        raise NotAStore(f"cannot read the database {shown}: {redact(first)}") from None
    finally:
        engine.dispose()
    _check_schema(shown, tables, version, default is not None)


def _check_schema(where: str, tables: set[str], version: str | None, has_default_experiment: bool) -> None:
    """An MLflow store at this MLflow's schema, which MLflow opens without creating or migrating anything."""
    from mlflow.store.db.utils import _get_latest_schema_revision
    from mlflow.version import VERSION as MLFLOW

    if not {"experiments", "runs"} <= tables:
        raise NotAStore(f"no MLflow store at {where}: the database has no MLflow tables (another program's database?)")
    expected = _get_latest_schema_revision()
    if version != expected:
        raise NotAStore(f"the MLflow store at {where} has schema {version}, MLflow {MLFLOW} reads {expected}: "
                        "upgrade a copy (mlflow db upgrade <uri>) or read it with the MLflow that made it")  # fmt: skip
    if not has_default_experiment:
        raise NotAStore(f"the MLflow store at {where} has no Default experiment (id 0), which MLflow would create")


def quoted(value: str) -> str:
    """`value` as a string literal in an MLflow filter (which has no escapes: a quote of the other kind)."""
    if "'" not in value:
        return f"'{value}'"
    if '"' not in value:
        return f'"{value}"'
    raise SystemExit(f"{value!r}: a name with both ' and \" cannot be searched for in MLflow; rename the sweep")
