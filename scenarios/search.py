"""``shipcosim search``: search-based testing of a design (docs/search.md).

The candidates of a method (:mod:`scenarios.searchmethods`) over a case's parameters
(:mod:`scenarios.searchspace`) run in batches on the sweep's Dask cluster; every run is a trial
of an Optuna study in a real database (SQLite at ``DIR/search.db`` unless ``--storage`` names
another), which is what a resumed or a second search reads.  The objective is smaller when the
design does worse and below 0 when it fails (:func:`objective`).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.files import atomic_write, creatable_dir
from scenarios.format import Scenario, select
from scenarios.outputs import no_links
from scenarios.searchmethods import METHODS, Method
from scenarios.searchspace import Param, SearchError, apply, parse_params

OBJECTIVES = ("min_clearance_os", "min_clearance_vs", "colreg", "time_lost")
#: the default threshold of ``--objective time_lost`` [s]
TIME_LOST = 600.0
#: where a search folder remembers the client that last wrote it (its trials in flight are
#: failed when the next one starts)
CLIENT_FILE = ".search-client"
#: the files a search writes in ``--out`` (``worst`` is a folder), and its default database
#: with the files SQLite keeps beside it
OUR_FILES = ("search.parquet", "search_random.parquet", "search.json", "progress.png",
             "worst.csv", "worst.targets.csv", "worst")
DB_FILES = ("search.db", "search.db-wal", "search.db-shm", "search.db-journal")


def objective(name: str, row: dict[str, Any], encounters: Sequence[dict[str, Any]],
              threshold: float = TIME_LOST, horizon: float | None = None) -> float:
    """The objective of one run (docs/search.md): the least clearance [m]; ``colreg``, the
    least over the targets of ``cpa_os`` where the rule held and ``-1 - max(0, -cpa_os)``
    where it was broken [m]; ``time_lost``, ``threshold - time_lost`` [s], and for a run that
    did not reach its path's end ``min(-threshold, threshold - horizon)`` (``horizon`` the
    case's ``t_end``: below every run that arrived, whose time lost is less than it).  ``nan``
    for a run that stopped on an error."""
    if row.get("stop_reason") == "error":
        return math.nan
    if name in ("min_clearance_os", "min_clearance_vs"):
        return float(row[name])
    if name == "time_lost":
        lost = row.get("time_lost")
        ok = isinstance(lost, int | float) and math.isfinite(float(lost))
        if ok:
            return threshold - float(lost)  # type: ignore[arg-type]
        return -threshold if horizon is None else min(-threshold, threshold - horizon)
    scores = [float(e["cpa_os"]) if e["colreg_ok"] else -1.0 - max(0.0, -float(e["cpa_os"]))
              for e in encounters]
    return min(scores) if scores else float(row["min_clearance_os"])


@dataclass
class Search:
    """One search, checked before anything runs."""

    scenario: Scenario
    params: list[Param]
    objective: str
    threshold: float
    budget: int
    method: str
    seed: int
    batch: int
    out: Path
    storage: str
    study: str
    keep: int
    plugins: tuple[tuple[str, str | None], ...] = ()
    argv: list[str] = field(default_factory=list)
    #: ``--force``: the study is started afresh, its earlier trials deleted
    force: bool = False

    def values(self, x: np.ndarray) -> dict[str, float]:
        """A point of the unit box as parameter values."""
        return {p.name: p.lo + float(xi) * (p.hi - p.lo) for p, xi in zip(self.params, x)}

    def point(self, values: dict[str, Any]) -> np.ndarray:
        return np.array([(float(values[p.name]) - p.lo) / (p.hi - p.lo) for p in self.params])


def _check_extra() -> None:
    import importlib.util

    for mod, pkg in (("optuna", "optuna"), ("cma", "cma"), ("sklearn", "scikit-learn")):
        if importlib.util.find_spec(mod) is None:
            raise SearchError(f"shipcosim search needs {pkg}: pip install -e '.[search]'")


def check_search(path: str | Path, case: str | None, specs: Sequence[str], obj: str,
                 budget: int, meth: str, out: str | Path, seed: int = 0,
                 batch: int | None = None, storage: str | None = None, keep: int = 5,
                 threshold: float | None = None, plugins: Sequence[str] = (),
                 targets: str | Path | None = None, study: str | None = None) -> Search:
    """Every flag checked, one line each, before anything is run or written."""
    _check_extra()
    from guidance.plugin import sources
    from scenarios.case import check_case
    from scenarios.scenario import load

    for flag, v, least in (("--budget", budget, 1), ("--keep", keep, 0), ("--seed", seed, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < least:
            raise SearchError(f"{flag} {v!r}: must be a whole number >= {least}")
    if batch is not None and (isinstance(batch, bool) or batch < 1):
        raise SearchError(f"--batch {batch!r}: must be a whole number >= 1")
    if obj not in OBJECTIVES:
        raise SearchError(f"--objective {obj!r}: choose one of {', '.join(OBJECTIVES)}")
    if meth not in METHODS:
        raise SearchError(f"--method {meth!r}: choose one of {', '.join(METHODS)}")
    if threshold is not None and obj != "time_lost":
        raise SearchError(f"--threshold: only --objective time_lost takes one, not {obj}")
    if threshold is not None and not (math.isfinite(threshold) and threshold > 0):
        raise SearchError(f"--threshold {threshold!r}: must be a positive, finite number of "
                          "seconds")
    srcs = sources(plugins)
    if not case:
        raise SearchError("search needs --case ID (one case of the file)")
    (sc,) = select(load(path, targets), [case], str(path))
    params = parse_params(specs, sc)
    check_case(apply(sc, params, {p.name: 0.5 * (p.lo + p.hi) for p in params}))  # the centre
    root = creatable_dir(out, "--out", SearchError)
    check_out(root, out, storage is None)
    check_storage(storage)
    url = storage or f"sqlite:///{root / 'search.db'}"
    name = _study_name(study, [sc.id, obj, meth, [(p.name, p.lo, p.hi) for p in params]])
    return Search(sc, params, obj, TIME_LOST if threshold is None else float(threshold),
                  budget, meth, seed, batch or 8, root, url, name, keep, srcs)


def _study_name(study: str | None, what: list[Any]) -> str:
    """``--study``, checked (Optuna's column holds 512 characters), or the name made from
    ``what`` (the case, the objective, the method and the box) when it is left out."""
    if study is None:
        key = json.dumps(what)
        return f"{what[0]}-{what[1]}-{what[2]}-{hashlib.sha256(key.encode()).hexdigest()[:8]}"
    if not 0 < len(study) <= 512:
        raise SearchError(f"--study {study[:40]!r}{'...' if len(study) > 40 else ''}: a "
                          "name of 1 to 512 characters (leave it out for one made from the "
                          "case, the objective, the method and the box)")
    return study


def check_storage(url: str | None) -> None:
    """What ``--storage URL`` can be told without connecting, before the cluster starts: an
    SQLAlchemy URL whose database kind and driver are installed and, for an SQLite file, whose
    folder exists and whose path is no folder (docs/search.md, The database).  A server that
    cannot be reached is found when the study is opened.  ``None`` is ``search.db``."""
    from sqlalchemy.engine import make_url

    if url is None or url == "memory":  # search.db in --out, or no database
        return

    def refuse(why: str) -> SearchError:
        return SearchError(f"--storage {url}: cannot be opened ({why})")

    try:
        u = make_url(url)
        u.get_dialect().import_dbapi()
    except Exception as e:  # ArgumentError, NoSuchModuleError, ImportError: the URL's fault
        raise refuse(f"{type(e).__name__}: {' '.join(str(e).split())[:200]}") from None
    if u.get_backend_name() == "sqlite" and u.database not in (None, "", ":memory:"):
        db = Path(u.database)
        if not db.parent.is_dir():
            raise refuse(f"{db.parent} is not a folder")
        if db.is_dir():
            raise refuse(f"{db} is a folder, not a database file")


def check_out(root: Path, out: str | Path, own_db: bool) -> None:
    """Nothing a search writes in ``root`` goes through a symbolic link or over something of
    another kind, and a folder holding any of its outputs is a search's (it has
    :data:`CLIENT_FILE`) before it is written again (docs/search.md, Outputs).  ``own_db``:
    the database is ``search.db`` here (the default ``--storage``)."""
    no_links(f"--out {out}", root, (*OUR_FILES, CLIENT_FILE, *(DB_FILES if own_db else ())),
             "worst", SearchError)
    if (root / CLIENT_FILE).is_file():
        return
    for name in OUR_FILES:  # (a database without the marker: a first client killed early)
        if (root / name).exists():
            raise SearchError(f"--out {out}: {root / name} exists and was not written by a "
                              f"shipcosim search (no {CLIENT_FILE}); move it away or choose "
                              "another --out")


# ============================================================================ the database
def open_study(s: Search) -> Any:
    """The search's Optuna study (made, or loaded to resume), on its storage."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    kw: dict[str, Any] = {}
    if s.storage.startswith("sqlite"):
        kw = {"engine_kwargs": {"connect_args": {"timeout": 120}}}
    storage: Any = None
    if s.storage == "memory":  # no database: an experiment that need not survive its process
        storage = optuna.storages.InMemoryStorage()
    # two clients making the same new database race for its schema: retried
    for attempt in range(6 if storage is None else 0):
        try:
            storage = optuna.storages.RDBStorage(s.storage, **kw)
            if s.storage.startswith("sqlite"):
                _write_ahead(storage.engine)
            break
        except Exception as e:
            racing = any(w in f"{type(e).__name__} {e}" for w in (
                "IntegrityError", "already exists", "database is locked"))
            if attempt == 5 or not racing:
                raise SearchError(f"--storage {s.storage}: cannot be opened "
                                  f"({type(e).__name__}: {' '.join(str(e).split())[:200]})"
                                  ) from None
            time.sleep(0.2 * (attempt + 1))
    sampler = (optuna.samplers.TPESampler(seed=s.seed, n_startup_trials=min(10, s.budget))
               if s.method == "tpe" else optuna.samplers.RandomSampler(seed=s.seed))
    if s.force:
        try:
            optuna.delete_study(study_name=s.study, storage=storage)
        except KeyError:  # no such study yet
            pass
    study = optuna.create_study(study_name=s.study, storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)
    _same_search(s, study)
    return study


def _same_search(s: Search, study: Any) -> None:
    """A study is continued only by the search that made it: the same box, and the same
    objective (with ``time_lost``, the same threshold), or its values would not compare
    (docs/search.md, The database)."""
    box = [[p.name, p.lo, p.hi] for p in s.params]
    want: dict[str, Any] = {"box": box, "objective": s.objective}
    if s.objective == "time_lost":
        want["threshold"] = s.threshold
    have = study.user_attrs
    if have.get("box") is None:
        for k, v in want.items():
            study.set_user_attr(k, v)
        return
    for k, v in want.items():
        if k in have and have[k] != v:
            what = {"box": "", "objective": "the objective ", "threshold": "time_lost with the "
                    "threshold "}[k]
            raise SearchError(f"--storage {s.storage}: study {s.study} searches {what}"
                              f"{have[k]}, not {v}")
        if k not in have:  # a study made before the threshold was kept
            study.set_user_attr(k, v)


def _write_ahead(engine: Any) -> None:
    """SQLite in write-ahead-log mode, synced at checkpoints (docs/search.md): a committed
    trial survives a killed client (an operating-system crash or a power cut may lose the last
    few), each commit no longer waits for the disk, and readers do not block the writer."""
    from sqlalchemy import event

    def pragmas(conn: Any, _record: Any) -> None:
        cur = conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    event.listen(engine, "connect", pragmas)
    engine.dispose()  # the connections made before the listener (the schema's) are closed


def distributions(s: Search) -> dict[str, Any]:
    import optuna

    return {p.name: optuna.distributions.FloatDistribution(p.lo, p.hi) for p in s.params}


def history(s: Search, study: Any, trials: Sequence[Any] | None = None
            ) -> list[tuple[int, np.ndarray, float]]:
    """Every finished trial as ``(batch, point, value)`` in the order they were made (of
    ``trials`` when the caller has just read them from the study)."""
    from optuna.trial import TrialState

    out = []
    if trials is None:
        trials = study.get_trials(deepcopy=False)
    for t in trials:
        if t.state not in (TrialState.COMPLETE, TrialState.FAIL):
            continue
        if set(t.params) != {p.name for p in s.params}:
            continue
        v = t.value if t.state == TrialState.COMPLETE and t.value is not None else math.nan
        out.append((int(meta(t).get("batch", 0)), s.point(t.params), float(v)))
    return out


def fail_stale(s: Search, study: Any, client: str) -> None:
    """The trials the previous client of this folder left running (it was killed) are failed;
    then this client is the folder's."""
    from optuna.trial import TrialState

    f = s.out / CLIENT_FILE
    old = f.read_text().strip() if f.is_file() else None
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        mine = old is not None and meta(t).get("client") == old
        # a trial asked for by a client killed before it could say whose it is
        orphan = "meta" not in t.user_attrs and t.datetime_start is not None and (
            datetime.now() - t.datetime_start).total_seconds() > 60
        if mine or orphan:
            study.tell(t.number, state=TrialState.FAIL)
    atomic_write(f, lambda p: p.write_text(client + "\n"))


@dataclass
class Pending:
    """A candidate being run: its parameter values, who asked for it, and for ``tpe`` the
    study's running trial (the other methods' candidates enter the study only when their run
    has finished: a killed client leaves nothing behind)."""

    params: dict[str, float]
    meta: dict[str, Any]
    trial: Any = None


def ask(s: Search, study: Any, meth: Method | None, n: int, client: str,
        batch: int, trials: Sequence[Any] | None = None, offset: int = 0) -> list[Pending]:
    """``n`` new candidates: the method's points, or Optuna's own (``tpe``, asked of the
    study); ``trials``, the study's trials if just read, and ``offset`` the candidates this
    client has in flight outside the study (their numbers are taken)."""
    m = {"client": client, "batch": batch, "method": s.method}
    if meth is None:
        out = []
        for _ in range(n):
            t = study.ask(distributions(s))
            mt = m | {"candidate": t.number}
            t.set_user_attr("meta", mt)
            out.append(Pending({k: float(v) for k, v in t.params.items()}, mt, t))
        return out
    if trials is None:
        trials = study.get_trials(deepcopy=False)
    base = len(trials) + offset
    nums = list(range(base, base + n))
    return [Pending(s.values(np.clip(x, 0.0, 1.0)), m | {"candidate": k})
            for k, x in zip(nums, meth.ask(nums, history(s, study, trials)))]


def tell(s: Search, study: Any, p: Pending, value: float,
         attrs: dict[str, Any] | None = None) -> None:
    """A finished candidate into the study: its objective (``nan``: a failed run) and
    ``attrs`` as its user attributes."""
    import optuna
    from optuna.trial import TrialState

    attrs = {"meta": p.meta} | (attrs or {})
    ok = math.isfinite(value)
    if p.trial is not None:
        for k, v in attrs.items():
            if k != "meta":
                p.trial.set_user_attr(k, v)
        if ok:
            study.tell(p.trial, value)
        else:
            study.tell(p.trial, state=TrialState.FAIL)
        return
    study.add_trial(optuna.trial.create_trial(
        params=p.params, distributions=distributions(s), value=value if ok else None,
        state=TrialState.COMPLETE if ok else TrialState.FAIL, user_attrs=attrs))


def meta(t: Any) -> dict[str, Any]:
    """A trial's ``client``, ``batch``, ``method`` and ``candidate`` (the number the method
    gave it when it proposed it; set when it was asked for)."""
    m = t.user_attrs.get("meta")
    return m if isinstance(m, dict) else {}


def new_client() -> str:
    return uuid.uuid4().hex


def finished(study: Any, trials: Sequence[Any] | None = None) -> tuple[int, int]:
    """How many trials are finished, and how many run (any client)."""
    from optuna.trial import TrialState

    ts = study.get_trials(deepcopy=False) if trials is None else trials
    done = sum(t.state in (TrialState.COMPLETE, TrialState.FAIL) for t in ts)
    return done, sum(t.state == TrialState.RUNNING for t in ts)


def record(s: Search, study: Any, p: Pending, result: dict[str, Any], wall: float) -> float:
    """One run's result into the study: the summary row, the objective (``nan``: failed)."""
    from scenarios.sweepout import jsonable

    row = result["row"]
    value = objective(s.objective, row, result.get("encounters", ()), s.threshold,
                      horizon(s, p.params) if s.objective == "time_lost" else None)
    broken = ",".join(f"{e['target']}:{e['encounter']}" for e in result.get("encounters", ())
                      if not e.get("colreg_ok", True))
    tell(s, study, p, value,
         {"run": {"row": jsonable(row), "wall_s": wall, "rule_broken": broken}})
    return value


def horizon(s: Search, params: dict[str, float]) -> float:
    """The simulated time [s] of the search's case at ``params`` (its ``t_end``, or the
    default made from the path and ``u_d``, either of which a search may set): what
    ``time_lost`` scores a run that never arrived against (docs/search.md, Objectives)."""
    import dataclasses

    from scenarios.scenario import t_end_of

    over = {k: float(params[k]) for k in ("t_end", "u_d") if k in params}
    sc = s.scenario
    return t_end_of(dataclasses.replace(sc, opts=sc.opts | over) if over else sc)


def table(s: Search, study: Any) -> pd.DataFrame:
    """``search.parquet``: one row per finished run of the study (every client's)."""
    from optuna.trial import TrialState

    from scenarios.scenario import SUMMARY_ALL

    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.FAIL)):
        run, m = t.user_attrs.get("run", {}), meta(t)
        summ = run.get("row", {})
        r: dict[str, Any] = {"trial": t.number, **{p.name: t.params.get(p.name)
                                                    for p in s.params}}
        r |= {"objective": t.value if t.state == TrialState.COMPLETE else math.nan,
              "method": m.get("method", ""), "batch": m.get("batch", 0),
              "candidate": int(m.get("candidate", t.number)),
              "client": m.get("client", ""), "run_wall_s": run.get("wall_s"),
              "rule_broken": run.get("rule_broken", "")}
        r |= {c: summ.get(c) for c in SUMMARY_ALL}
        rows.append(r)
    cols = ["trial", *[p.name for p in s.params], "objective", "method", "batch", "candidate",
            "client", "run_wall_s", "rule_broken", *SUMMARY_ALL]
    return pd.DataFrame(rows, columns=cols)


def run_point(s: Search, cand: Pending) -> Any:
    """A candidate's run: the case with its values (checked), as a sweep run."""
    from scenarios.sweepplan import Run, run_id

    values = {p.name: float(cand.params[p.name]) for p in s.params}
    sc = apply(s.scenario, s.params, values)
    params = tuple(sorted((k, repr(v)) for k, v in values.items()))
    return Run(run_id(sc.id, params), sc, params)

