"""Pure parts of the report: number formatting, LaTeX/Markdown layout, aggregation, bolding, the
figure bands, tag normalisation and the missing-run logic (no MLflow store needed)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from uavfuse.errors import ConfigError
from uavfuse.report.collect import CELL, StudyRuns, canonical, missing_runs
from uavfuse.report.figures import NoData, band, reliability_bins
from uavfuse.report.layout import Block, Column, Stat, Table, Text, aggregate, bold_best
from uavfuse.report.render import stat_md, stat_tex, tex_escape, to_latex, to_markdown
from uavfuse.report.tables import NOT_AVAILABLE_ATTRIBUTES, attribute_table


def test_stat_formats():
    s = Stat(0.85, np.std([0.8, 0.9], ddof=1), 2)
    assert stat_md(s, 2) == "0.850 ± 0.071"
    assert stat_tex(s, 2) == r"$0.850 \pm 0.071$"
    assert stat_md(Stat(0.944, float("nan"), 1), 1) == "0.944 ± —"
    assert stat_tex(Stat(0.944, float("nan"), 1), 1) == r"$0.944 \pm \mbox{---}$"
    assert stat_md(Stat(float("nan"), float("nan"), 0), 3) == "—" == stat_md(Stat(0.5, 0.1, 0), 3)
    assert stat_md(Stat(0.5, 0.1, 2, bold=True), 3) == "**0.500 ± 0.100** (n=2)"
    assert stat_tex(Stat(0.5, 0.1, 2, bold=True, mark="dagger"), 2) == r"$\mathbf{0.500 \pm 0.100}^{\dagger}$"
    assert stat_md(Stat(0.715, 0.0383, 3, digits=1, percent=True), 3) == "71.5 ± 3.8 %"
    assert stat_tex(Stat(0.715, 0.0383, 3, digits=1, percent=True), 3) == r"$71.5 \pm 3.8$\%"
    assert stat_tex(Stat(1.2e-7, 3e-8, 3, digits=1, fmt="e"), 3) == r"$1.2\times10^{-7} \pm 3.0\times10^{-8}$"
    assert stat_tex(Stat(-0.339, 0.01, 2), 3) == r"$-0.339 \pm 0.010$~(n=2)"


def test_tex_escape():
    assert tex_escape("a_b & 50% — σ̂² ≥ x") == r"a\_b \& 50\% --- $\hat{\sigma}^2$ $\geq$ x"
    assert tex_escape(r"\x{y}") == r"\textbackslash{}x\{y\}"


def _table() -> Table:
    columns = (Column("Model", "Model", "l"), Column("a", "a", "c", "G"), Column("b", "b", "c", "G"))
    blocks = (
        Block(((Text("IR"), Stat(0.5, 0.1, 2), Stat(0.6, 0.1, 2)),)),
        Block(((Text("x_y"), Stat(0.4, 0.1, 1), Text("—")),), title="tiers"),
    )
    return Table("k", "T", "cap", pd.DataFrame({"a": [1]}), columns, blocks, ("note one",))


def test_latex_layout_is_booktabs_with_group_rules():
    tex = to_latex(_table())
    body = tex[tex.index(r"\begin{tabular}") :].splitlines()
    assert body[0] == r"\begin{tabular}{lcc}" and body[1] == r"\toprule"
    assert body[2] == r" & \multicolumn{2}{c}{G} \\" and body[3] == r"\cmidrule(lr){2-3}"
    assert body[4] == r"Model & a & b \\" and body[5] == r"\midrule"
    assert body[6] == r"IR & $0.500 \pm 0.100$ & $0.600 \pm 0.100$ \\"
    assert body[7] == r"\midrule" and body[8] == r"\multicolumn{3}{l}{\textit{tiers}} \\"
    assert body[9] == r"x\_y & $0.400 \pm \mbox{---}$~(n=1) & --- \\"
    assert body[10:] == [r"\bottomrule", r"\end{tabular}"]
    assert "% note one" in tex


def test_markdown_layout():
    md = to_markdown(_table()).splitlines()
    assert md[0] == "| Model | a (G) | b (G) |" and md[1] == "|---|---|---|"
    assert md[3] == "| *tiers* |  |  |"
    assert md[4] == "| x_y | 0.400 ± — (n=1) | — |"
    assert "mean ± std over n=2 seeds per cell (std ddof=1) unless marked (n=k)." in md


def test_aggregate_uses_ddof1_and_ignores_nan():
    tidy = pd.DataFrame({"k": ["a", "a", "a", "b"], "value": [0.8, 0.9, np.nan, 0.3]})
    agg = aggregate(tidy, ["k"]).set_index("k")
    assert agg.at["a", "mean"] == pytest.approx(0.85) and agg.at["a", "std"] == pytest.approx(
        0.0707107, abs=1e-7
    )
    assert agg.at["a", "n"] == 2 and agg.at["b", "n"] == 1 and np.isnan(agg.at["b", "std"])


def test_bold_best_ties_direction_and_dagger():
    cells = [Stat(0.9004, 0, 2), Stat(0.8996, 0, 2), Stat(0.95, 0, 2, mark="dagger"), Stat(0.1, 0, 0)]
    bold = [c.bold for c in bold_best(cells, True)]
    assert bold == [True, True, False, False]  # 0.900 == 0.900 at 3 decimals; † not ranked; n=0 skipped
    assert [c.bold for c in bold_best(cells, False)] == [True, True, False, False]
    assert [c.bold for c in bold_best(cells[:2] + [Stat(0.5, 0, 2)], False)] == [False, False, True]
    assert not any(c.bold for c in bold_best(cells, None))


def test_band_interpolates_on_the_common_range():
    a = pd.DataFrame({"x": [0.0, 1.0], "y": [0.0, 1.0]})
    b = pd.DataFrame({"x": [0.2, 0.5, 0.8], "y": [1.0, 1.0, 1.0]})
    grid, mean, std = band([a, b], "x", "y", points=7)
    assert grid[0] == pytest.approx(0.2) and grid[-1] == pytest.approx(0.8)
    assert mean[3] == pytest.approx(0.75) and std[3] == pytest.approx(0.5 / np.sqrt(2))
    grid, single, single_std = band([a.iloc[::-1]], "x", "y")  # a shared grid is kept as is (sorted)
    assert grid.tolist() == [0.0, 1.0] and single.tolist() == [0.0, 1.0] and np.isnan(single_std).all()
    grid, mean, std = band([a, a.assign(y=[1.0, 3.0])], "x", "y")
    assert mean.tolist() == [0.5, 2.0] and std == pytest.approx([np.sqrt(0.5), np.sqrt(2.0)])
    with pytest.raises(NoData):
        band([pd.DataFrame({"x": [np.nan], "y": [1.0]})], "x", "y")


def test_reliability_bins_average_only_populated_bins():
    s0 = pd.DataFrame({"bin_lo": [0.0, 0.5], "bin_hi": [0.5, 1.0], "confidence": [0.3, 0.8],
                       "accuracy": [0.2, 0.9], "count": [4, 6]})  # fmt: skip
    s1 = s0.assign(accuracy=[np.nan, 0.7], count=[0, 10])
    bins = reliability_bins([s0, s1]).set_index("bin_lo")
    assert bins.at[0.0, "n"] == 1 and bins.at[0.0, "accuracy"] == pytest.approx(0.2)
    assert bins.at[0.5, "accuracy"] == pytest.approx(0.8) and bins.at[0.5, "count"] == 16
    assert bins.at[0.5, "accuracy_std"] == pytest.approx(np.std([0.9, 0.7], ddof=1))


def test_canonical_tags():
    assert canonical("lambda", "1") == canonical("lambda", 1.0) == "1.0"
    assert canonical("lambda", None) == "" and canonical("lambda", float("nan")) == ""
    assert canonical("theta_cls", "AUTO") == "auto" and canonical("theta_cls", "0.50") == "0.5"
    assert canonical("seed", " 3 ") == 3 and canonical("fusion", "DBF") == "dbf"
    with pytest.raises(ConfigError, match="lambda"):
        canonical("lambda", "one")


def _study(rows) -> StudyRuns:
    evals = pd.DataFrame(rows, columns=[*CELL, "status", "run_id"])
    evals["counted"] = evals["status"] == "FINISHED"
    return StudyRuns("sqlite:///x.db", "e", "1", evals, pd.DataFrame(), pd.DataFrame(), None, {}, None)


def test_missing_runs_logic():
    study = _study(
        [
            (0, "ir", "1.0", "auto", "vacuous", "FINISHED", "r1"),
            (0, "dbf", "1.0", "auto", "vacuous", "FINISHED", "r2"),
            (0, "dbf", "1.0", "auto", "vacuous", "FAILED", "r3"),  # superseded by r2: not listed
            (1, "ir", "1.0", "auto", "vacuous", "RUNNING", "r4"),
            (0, "gated", "1.0", "auto", "vacuous", "KILLED", "r5"),  # not expected, still listed
        ]
    )
    expected = [{"seed": s, "fusion": m, "lambda": "1"} for s in (0, 1, 2) for m in ("ir", "dbf")]
    out = missing_runs(study, expected)
    got = {(r.seed, r.fusion): (r.status, r.run_id) for r in out.itertuples()}
    assert got == {
        (1, "ir"): ("RUNNING", "r4"),
        (1, "dbf"): ("missing", ""),
        (2, "ir"): ("missing", ""),
        (2, "dbf"): ("missing", ""),
        (0, "gated"): ("KILLED", "r5"),
    }
    assert len(missing_runs(study, None)) == 2
    with pytest.raises(ConfigError, match="device"):
        missing_runs(study, [{"seed": 0, "device": "cpu"}])


def test_attribute_table_without_input_says_so():
    for empty in (None, pd.DataFrame()):
        table = attribute_table(empty, "antiuav")
        assert not table.available and table.tidy["note"].tolist() == [NOT_AVAILABLE_ATTRIBUTES]
        assert NOT_AVAILABLE_ATTRIBUTES in to_markdown(table) and NOT_AVAILABLE_ATTRIBUTES in to_latex(table)
