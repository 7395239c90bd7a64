"""Read one study's runs from MLflow into tidy pandas frames (schema: the package docstring).

One ``MlflowClient`` does everything, with no global tracking state and no environment variables: its
paged ``search_runs`` returns every run of the experiment; artifact CSVs are read straight from disk
when the artifact store is a local folder (the default) and downloaded through the client otherwise,
only for the files a table or figure needs.

Conventions fixed here:

- Tags are normalised before comparison: ``seed`` → int (required on eval runs); ``lambda`` →
  ``repr(float)`` so "1" and "1.0" are one value ("" when absent); ``theta_cls`` → "auto" or
  ``repr(float)``; ``fusion`` and ``encoding`` lower-case ("" when absent).
- A table cell is :data:`CELL` (seed, fusion, lambda, theta_cls, encoding; the split is a metric
  prefix). Several FINISHED runs of one cell differ in their identity (an evaluation setting such
  as the Acc variant, the inputs or the evaluation code changed, or the same job ran twice): the
  cell counts only its most recently requested run (tag ``requested_at``, else the start time), so
  the numbers of one table cell always come from one identity and never mix. The others are listed
  in :attr:`StudyRuns.superseded` with what differs from the counted run.
- Runs that are not FINISHED (FAILED, KILLED, RUNNING, SCHEDULED) never count.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse
from urllib.request import url2pathname

import numpy as np
import pandas as pd
from mlflow.exceptions import MlflowException
from mlflow.tracking import MlflowClient

from uavfuse.errors import ConfigError, DatasetError
from uavfuse.names import EVAL_SPLITS, REPORT_ORDER

CELL = ("seed", "fusion", "lambda", "theta_cls", "encoding")
RUN_COLUMNS = ("identity", "acc_variant", "code_version", "dataset", "git_sha")
DEFAULT_LAMBDA = 1.0
DEFAULT_ENCODING = "vacuous"
DEFAULT_THETA = "auto"
_DOWNLOAD_WORKERS = 8
_PAGE = 1000


def canonical(key: str, value) -> str | int:
    """Normalised value of identity tag ``key`` (module docs); raises ConfigError if unparsable."""
    text = "" if value is None or (isinstance(value, float) and value != value) else str(value).strip()
    try:
        if key == "seed":
            return int(text)
        if key == "lambda":
            return repr(float(text)) if text else ""
        if key == "theta_cls":
            return text.lower() if text.lower() in ("", "auto") else repr(float(text))
    except ValueError as err:
        raise ConfigError(f"tag {key}={value!r} is not a number") from err
    if key in ("fusion", "encoding"):
        return text.lower()
    return text


@dataclass(frozen=True)
class StudyRuns:
    """Every run of one experiment.

    ``evals``: one row per eval run (any status) with run_id, status, start_time, requested_at,
    artifact_uri, attributes and :data:`RUN_COLUMNS` (tags, "" when absent), ``params`` (dict of the
    run's ``eval.*`` and ``inputs.*`` params), the :data:`CELL` columns and ``counted`` (bool).
    ``metrics``: tidy metrics of the counted eval runs — run_id, CELL, split, metric, value.
    ``superseded``: FINISHED eval runs not counted — CELL, run_id, identity, acc_variant,
    code_version, git_sha, the same of the counted run (``kept_…``) and ``changed`` (the settings,
    inputs or code version that differ, "" for a repeat of the same identity).
    ``bench``: tidy metrics of the newest FINISHED bench run (method, metric, value; method "" for
    the run-level scalars) or None; ``bench_tags`` its device / input_hw / run_id.
    ``parent_run_id``: the newest ``kind=study`` run, or None.
    """

    tracking_uri: str
    experiment: str
    experiment_id: str
    evals: pd.DataFrame
    metrics: pd.DataFrame
    superseded: pd.DataFrame
    bench: pd.DataFrame | None
    bench_tags: dict[str, str]
    parent_run_id: str | None


def _search_runs(client: MlflowClient, experiment_id: str) -> pd.DataFrame:
    """Every run of the experiment, one row each: run_id, status, start_time (UTC), artifact_uri and
    ``tags.*``, ``params.*``, ``metrics.*`` columns (latest metric values), paged through the client."""
    rows, token = [], None
    while True:
        page = client.search_runs([experiment_id], max_results=_PAGE, page_token=token)
        for run in page:
            row = {
                "run_id": run.info.run_id,
                "status": run.info.status,
                "start_time": pd.Timestamp(run.info.start_time, unit="ms", tz="UTC"),
                "artifact_uri": run.info.artifact_uri,
            }
            row.update({f"tags.{k}": v for k, v in run.data.tags.items()})
            row.update({f"params.{k}": v for k, v in run.data.params.items()})
            row.update({f"metrics.{k}": v for k, v in run.data.metrics.items()})
            rows.append(row)
        token = page.token
        if not token:
            break
    return pd.DataFrame(rows)


def _check_store(tracking_uri: str, experiment: str) -> None:
    """A sqlite URI whose file does not exist is an error (MLflow would silently create it)."""
    prefix = "sqlite:///"
    if tracking_uri.startswith(prefix):
        path = Path(tracking_uri[len(prefix) :].split("?", 1)[0])
        if str(path) != ":memory:" and not path.exists():
            raise ConfigError(
                f"experiment {experiment!r} not found: tracking URI {tracking_uri} points to {path}, "
                "which does not exist"
            )


def _tag(frame: pd.DataFrame, name: str) -> pd.Series:
    column = f"tags.{name}"
    if column not in frame:
        return pd.Series([""] * len(frame), index=frame.index, dtype=object)
    return frame[column].astype(object).where(frame[column].notna(), "")


def _params(runs: pd.DataFrame) -> list[dict[str, str]]:
    columns = [c for c in runs.columns if c.startswith(("params.eval.", "params.inputs."))]
    return [
        {c[len("params.") :]: v for c, v in zip(columns, row, strict=True) if isinstance(v, str)}
        for row in runs[columns].itertuples(index=False)
    ]


def _requested_at(runs: pd.DataFrame) -> pd.Series:
    """``requested_at`` tag (ms) where set, else the start time in ms."""
    start = pd.to_datetime(runs["start_time"], utc=True)
    start_ms = (start - pd.Timestamp(0, tz="UTC")) // pd.Timedelta(milliseconds=1)
    tag = pd.to_numeric(_tag(runs, "requested_at").replace("", np.nan), errors="coerce")
    return tag.fillna(start_ms).astype("int64")


def _eval_table(runs: pd.DataFrame) -> pd.DataFrame:
    table = pd.DataFrame(
        {
            "run_id": runs["run_id"],
            "status": runs["status"],
            "start_time": runs["start_time"],
            "requested_at": _requested_at(runs) if len(runs) else pd.Series(dtype="int64"),
            "artifact_uri": runs["artifact_uri"],
            "attributes": _tag(runs, "attributes"),
            **{name: _tag(runs, name) for name in RUN_COLUMNS},
        }
    )
    table["params"] = pd.Series(_params(runs), index=runs.index, dtype=object)
    for key in CELL:
        values = []
        for run_id, raw in zip(runs["run_id"], _tag(runs, key), strict=True):
            if key == "seed" and raw == "":
                raise ConfigError(f"eval run {run_id} has no 'seed' tag")
            try:
                values.append(canonical(key, raw))
            except ConfigError as err:
                raise ConfigError(f"eval run {run_id}: {err}") from err
        table[key] = pd.Series(values, index=runs.index, dtype=object)
    table["seed"] = table["seed"].astype(int)
    table = table.sort_values(["requested_at", "start_time", "run_id"], ascending=False, kind="stable")
    finished = table["status"] == "FINISHED"
    newest = ~table[finished].duplicated(list(CELL), keep="first")
    table["counted"] = False
    table.loc[newest[newest].index, "counted"] = True
    return table.reset_index(drop=True)


def _changed(run: pd.Series, kept: pd.Series) -> str:
    """The params and code version by which a superseded run differs from the counted one."""
    a, b = run["params"], kept["params"]
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k) and k != "eval.code_version")
    parts = [f"{k}: {a.get(k, '—')} → {b.get(k, '—')}" for k in keys]
    if run["code_version"] != kept["code_version"]:
        parts.append(f"code_version: {run['code_version'] or '—'} → {kept['code_version'] or '—'}")
    return "; ".join(parts)


SUPERSEDED_COLUMNS = [
    *CELL,
    "run_id",
    "identity",
    "acc_variant",
    "code_version",
    "git_sha",
    "kept_run_id",
    "kept_identity",
    "kept_acc_variant",
    "kept_code_version",
    "kept_git_sha",
    "changed",
]


def _superseded(evals: pd.DataFrame) -> pd.DataFrame:
    finished = evals[evals["status"] == "FINISHED"]
    kept = finished[finished["counted"]].set_index(list(CELL))
    rows = []
    for _, run in finished[~finished["counted"]].iterrows():
        winner = kept.loc[tuple(run[list(CELL)])]
        rows.append(
            {
                **{k: run[k] for k in CELL},
                **{k: run[k] for k in ("run_id", "identity", "acc_variant", "code_version", "git_sha")},
                "kept_run_id": winner["run_id"],
                **{f"kept_{k}": winner[k] for k in ("identity", "acc_variant", "code_version", "git_sha")},
                "changed": _changed(run, winner),
            }
        )
    return pd.DataFrame(rows, columns=SUPERSEDED_COLUMNS)


def _tidy_metrics(runs: pd.DataFrame, evals: pd.DataFrame) -> pd.DataFrame:
    counted = evals.loc[evals["counted"], ["run_id", *CELL]]
    columns = [c for c in runs.columns if c.startswith("metrics.") and c[8:].split("/", 1)[0] in EVAL_SPLITS]
    wide = runs.loc[runs["run_id"].isin(counted["run_id"]), ["run_id", *columns]]
    long = wide.melt(id_vars="run_id", var_name="name", value_name="value").dropna(subset=["value"])
    parts = long["name"].astype(str).str.extract(r"^metrics\.([^/]+)/(.+)$")
    long = long.assign(split=parts[0], metric=parts[1]).drop(columns="name")
    out = counted.merge(long, on="run_id", how="inner")
    return out[["run_id", *CELL, "split", "metric", "value"]].reset_index(drop=True)


def _bench(runs: pd.DataFrame) -> tuple[pd.DataFrame | None, dict[str, str]]:
    bench = runs[(_tag(runs, "kind") == "bench") & (runs["status"] == "FINISHED")]
    if bench.empty:
        return None, {}
    newest = bench.sort_values(["start_time", "run_id"], ascending=False).iloc[:1]
    row = newest.iloc[0]
    values = row[[c for c in bench.columns if c.startswith("metrics.")]].dropna()
    names = values.index.str.slice(8)
    method = [n.split("/", 1)[0] if "/" in n else "" for n in names]
    metric = [n.split("/", 1)[1] if "/" in n else n for n in names]
    tidy = pd.DataFrame({"method": method, "metric": metric, "value": values.to_numpy(float)})
    tags = {
        "run_id": str(row["run_id"]),
        "device": str(_tag(newest, "device").iloc[0]),
        "input_hw": str(_tag(newest, "input_hw").iloc[0]),
        "bench_runs": str(len(bench)),
    }
    return tidy, tags


def collect_runs(tracking_uri: str, experiment: str) -> StudyRuns:
    """All runs of ``experiment`` at ``tracking_uri`` (module conventions). A missing store or
    experiment raises ConfigError naming both."""
    _check_store(tracking_uri, experiment)
    client = MlflowClient(tracking_uri)
    found = client.get_experiment_by_name(experiment)
    if found is None or found.lifecycle_stage != "active":
        raise ConfigError(f"experiment {experiment!r} not found in MLflow tracking URI {tracking_uri}")
    runs = _search_runs(client, found.experiment_id)
    if runs.empty:
        runs = pd.DataFrame(columns=["run_id", "status", "start_time", "artifact_uri"])
    kind = _tag(runs, "kind")
    evals = _eval_table(runs[kind == "eval"])
    bench, bench_tags = _bench(runs)
    study = runs[kind == "study"].sort_values(["start_time", "run_id"], ascending=False)
    return StudyRuns(
        tracking_uri=tracking_uri,
        experiment=experiment,
        experiment_id=str(found.experiment_id),
        evals=evals,
        metrics=_tidy_metrics(runs, evals),
        superseded=_superseded(evals),
        bench=bench,
        bench_tags=bench_tags,
        parent_run_id=str(study["run_id"].iloc[0]) if len(study) else None,
    )


@dataclass(frozen=True)
class Selection:
    """The counted eval runs a table set is built from: ``runs`` (rows of ``StudyRuns.evals``), the
    encoding and θ_cls tag chosen for all methods, and the λ chosen per method."""

    runs: pd.DataFrame
    encoding: str
    theta_cls: str
    lambdas: dict[str, str]

    def metrics(self, study: StudyRuns) -> pd.DataFrame:
        """Tidy metrics (StudyRuns.metrics rows) of the selected runs."""
        return study.metrics[study.metrics["run_id"].isin(self.runs["run_id"])]


def _choose(values: Sequence[str], preferred: str, what: str) -> str:
    unique = sorted(set(values))
    if preferred in unique:
        return preferred
    if len(unique) == 1:
        return unique[0]
    raise ConfigError(f"{what}: default {preferred!r} not among the logged values {unique}; pass one of them")


def select_runs(
    study: StudyRuns,
    *,
    lam: float = DEFAULT_LAMBDA,
    encoding: str = DEFAULT_ENCODING,
    theta_cls: str = DEFAULT_THETA,
) -> Selection:
    """The counted runs at one encoding and θ_cls tag (over all methods) and one λ per method.

    Each choice takes the requested value if it was logged, else the only logged value; with several
    values and none of them the requested one it raises ConfigError (the report would be ambiguous).
    """
    counted = study.evals[study.evals["counted"]]
    if counted.empty:
        return Selection(counted, canonical("encoding", encoding), canonical("theta_cls", theta_cls), {})
    enc = _choose(counted["encoding"].tolist(), canonical("encoding", encoding), "encoding")
    counted = counted[counted["encoding"] == enc]
    theta = _choose(counted["theta_cls"].tolist(), canonical("theta_cls", theta_cls), "theta_cls")
    counted = counted[counted["theta_cls"] == theta]
    lambdas = {
        method: _choose(group["lambda"].tolist(), canonical("lambda", lam), f"lambda of {method}")
        for method, group in counted.groupby("fusion", sort=False)
    }
    rank = {m: i for i, m in enumerate(REPORT_ORDER)}
    lambdas = dict(sorted(lambdas.items(), key=lambda kv: (rank.get(kv[0], len(rank)), kv[0])))
    keep = counted["lambda"] == counted["fusion"].map(lambdas)
    return Selection(counted[keep], enc, theta, lambdas)


def missing_runs(study: StudyRuns, expected: Sequence[Mapping[str, object]] | None) -> pd.DataFrame:
    """Expected runs with no FINISHED run, and every non-FINISHED eval run whose identity has no
    FINISHED run. Columns CELL (expected keys not given are ""), status ("missing" or the MLflow
    status of the newest matching run), run_id ("" when missing)."""
    evals = study.evals
    done = evals[evals["status"] == "FINISHED"]
    rows: list[dict] = []
    listed: set[str] = set()
    for spec in expected or ():
        unknown = set(spec) - set(CELL)
        if unknown:
            raise ConfigError(f"expected run {dict(spec)} has keys {sorted(unknown)}; allowed: {CELL}")
        want = {k: canonical(k, v) for k, v in spec.items()}
        match = pd.Series(True, index=evals.index)
        for key, value in want.items():
            match &= evals[key] == value
        if (match & (evals["status"] == "FINISHED")).any():
            continue
        row = {key: want.get(key, "") for key in CELL}
        others = evals[match]
        if others.empty:
            rows.append({**row, "status": "missing", "run_id": ""})
        else:
            first = others.iloc[0]
            rows.append({**row, "status": first["status"], "run_id": first["run_id"]})
            listed.update(others["run_id"])
    finished_ids = set(map(tuple, done[list(CELL)].to_numpy().tolist()))
    for _, run in evals[evals["status"] != "FINISHED"].iterrows():
        if run["run_id"] in listed or tuple(run[list(CELL)]) in finished_ids:
            continue
        rows.append({**{k: run[k] for k in CELL}, "status": run["status"], "run_id": run["run_id"]})
    return pd.DataFrame(rows, columns=[*CELL, "status", "run_id"])


def fetch_csvs(
    study: StudyRuns,
    runs: pd.DataFrame,
    path: str,
    *,
    required: Sequence[str] = (),
    index_col: int | None = None,
) -> dict[str, pd.DataFrame]:
    """``path`` (an artifact CSV) of each run in ``runs`` (StudyRuns.evals rows), parsed by pandas;
    keyed by run_id. Runs that lack the file are left out; a file that does not parse or lacks a
    ``required`` column raises DatasetError naming the run and the artifact."""

    client = MlflowClient(study.tracking_uri)

    def one(run_id: str, root: str, dst: str) -> tuple[str, pd.DataFrame | None]:
        local = _local_artifact(root, path)
        if local is None:
            os.makedirs(dst, exist_ok=True)
            try:
                local = client.download_artifacts(run_id, path, dst)
            except (MlflowException, OSError):
                return run_id, None
        elif not Path(local).is_file():
            return run_id, None
        try:
            frame = pd.read_csv(local, index_col=index_col)
        except (ValueError, pd.errors.ParserError) as err:
            raise DatasetError(f"run {run_id}: artifact {path} is not a readable CSV ({err})") from err
        lacking = sorted(set(required) - set(frame.columns))
        if lacking:
            raise DatasetError(f"run {run_id}: artifact {path} lacks the columns {lacking}")
        return run_id, frame

    if runs.empty:
        return {}
    with tempfile.TemporaryDirectory(prefix="uavfuse-report-") as tmp:
        jobs = [
            (r, u, os.path.join(tmp, r)) for r, u in zip(runs["run_id"], runs["artifact_uri"], strict=True)
        ]
        with ThreadPoolExecutor(max_workers=min(_DOWNLOAD_WORKERS, len(jobs))) as pool:
            results = list(pool.map(lambda job: one(*job), jobs))
    return {run_id: frame for run_id, frame in results if frame is not None}


def _local_artifact(artifact_uri: str, path: str) -> str | None:
    """The file behind ``<artifact_uri>/<path>`` when the artifact store is a local folder, else None."""
    parsed = urlparse(artifact_uri)
    if parsed.scheme == "file":
        return os.path.join(url2pathname(parsed.path), path)
    if parsed.scheme == "" and artifact_uri:
        return os.path.join(artifact_uri, path)
    return None


def stack_csvs(frames: Mapping[str, pd.DataFrame], runs: pd.DataFrame) -> pd.DataFrame:
    """Concatenate per-run CSVs read with ``index_col``, adding the run's ``seed`` and ``fusion``
    columns; a non-range index (subset name, size bin) becomes a column named ``index``."""
    info = runs.set_index("run_id")
    parts = []
    for run_id, frame in frames.items():
        part = (
            frame.copy()
            if isinstance(frame.index, pd.RangeIndex)
            else frame.rename_axis("index").reset_index()
        )
        parts.append(part.assign(seed=int(info.at[run_id, "seed"]), fusion=info.at[run_id, "fusion"]))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
