"""``DIR/report.html`` in a real browser (issue 16): Debian's Chromium, headless, driven by
Playwright: the sortable summary table, the replay's slider, no console errors, and a
screenshot kept as a test artifact (``$SHIPCOSIM_ARTIFACTS``, default ``build/artifacts``)."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from scenarios.cli import main

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
#: the flags a closed network needs (no background connections) and root needs (no sandbox)
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        # whatever the page tries, the browser can resolve no name
        "--host-resolver-rules=MAP * ~NOTFOUND"]
#: a user string (an FMU's file name in the error column) that would end a JSON data
#: element badly embedded in the page
HOSTILE = "ship<!--<script>.fmu </script><b>x</b> &amp;"


@pytest.fixture(scope="module")
def report(cli_study: Path) -> Path:
    """The report of ``cli_study``: Imazu 1 and 21, then 7.3.1 and 7.3.1-ship, run into one
    folder."""
    return cli_study / "report.html"


def test_the_report_is_one_self_contained_page_of_every_case(report: Path) -> None:
    import re

    html = report.read_text(encoding="utf-8")
    # no script or style sheet from elsewhere: Bokeh's code is inline (the browser test also
    # checks that opening it asks the network for nothing)
    assert not re.search(r"<(script|link)[^>]+(src|href)=[\"']https?:", html)
    for cid in ("imazu_1", "imazu_21", "7.3.1", "7.3.1-ship"):  # a --case rerun adds
        assert f'"{cid}"' in html


@pytest.fixture(scope="module")
def thesis_report(report: Path, thesis_results: dict, tmp_path_factory: pytest.TempPathFactory
                  ) -> Path:
    """A report of the whole thesis study (its fourteen cases) beside the four cases of
    ``report`` with their figures, one of them with a hostile string in its error column."""
    from scenarios.outputs import MARKER
    from scenarios.report import write_case, write_summary

    out = tmp_path_factory.mktemp("thesis-report") / "out"
    shutil.copytree(report.parent, out)
    for cid, res in thesis_results.items():
        if not (out / cid).exists():
            write_case(res, out, figures=False, outputs=("parquet", "report"))
    marker = out / "imazu_1" / MARKER
    m = json.loads(marker.read_text(encoding="utf-8"))
    m["summary"]["error"] = HOSTILE
    marker.write_text(json.dumps(m), encoding="utf-8")
    write_summary(list(thesis_results.values()), out, report=True, comparison=False)
    return out / "report.html"


def test_the_report_works_in_a_real_browser(thesis_report: Path) -> None:
    assert Path(CHROMIUM).is_file(), (f"{CHROMIUM} not found: the browser test needs Debian's "
                                      "chromium (tools/test, the README's test command, "
                                      "installs it)")
    from playwright.sync_api import sync_playwright

    art = Path(os.environ.get("SHIPCOSIM_ARTIFACTS", ROOT / "build" / "artifacts"))
    art.mkdir(parents=True, exist_ok=True)
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 1400})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            remote: list[str] = []
            page.on("request", lambda r: remote.append(r.url)
                    if not r.url.startswith(("file:", "data:", "blob:")) else None)
            summary = pd.read_csv(thesis_report.parent / "summary.csv", dtype={"id": str})
            page.goto(thesis_report.as_uri())
            page.wait_for_selector(".slick-header-column", timeout=30_000)
            # every root rendered: the table and a replay per case, though one cell holds a
            # string that would end a badly embedded data element
            assert len(summary) == 16  # the fourteen thesis cases and two of Imazu
            page.wait_for_function(f"() => window.Bokeh && Bokeh.documents.length == "
                                   f"{1 + len(summary)}", timeout=60_000)
            assert page.title() == f"shipcosim report: {thesis_report.parent.name}"
            headers = page.locator(".slick-header-column").all_inner_texts()
            assert headers[:3] == ["id", "stop_reason", "t_end"]
            assert page.locator(".slick-viewport").first.evaluate("e => e.scrollHeight") > 0
            # sorting by a column reorders the rows: the least ship clearance first
            page.locator(".slick-header-column", has_text="min_clearance_os").first.click()
            first = page.locator(".slick-row").first.locator(".slick-cell").first.inner_text()
            assert first == summary.loc[summary["min_clearance_os"].idxmin(), "id"]
            # the hostile string arrived whole, as data, and made no element of its own
            errors_col = page.evaluate("""() => Bokeh.documents.map(d =>
                d.get_model_by_name('summary')).filter(m => m)[0].source.data.error""")
            assert HOSTILE in list(errors_col)
            assert page.evaluate("() => [...document.querySelectorAll('b')]"
                                 ".filter(e => e.textContent == 'x').length") == 0
            # the replay of the first tab: the slider moves the encounter on
            text = page.get_by_text("clearance VS").first
            assert text.inner_text().startswith("t = 0.0 s")
            handle = page.locator(".noUi-handle").first
            box = handle.bounding_box()
            assert box is not None
            y = box["y"] + box["height"] / 2
            page.mouse.move(box["x"] + box["width"] / 2, y)
            page.mouse.down()
            page.mouse.move(box["x"] + 300, y, steps=10)
            page.mouse.up()
            page.wait_for_timeout(300)
            moved = text.inner_text()
            assert not moved.startswith("t = 0.0 s") and "own ship" in moved
            page.screenshot(path=str(art / "report_replay.png"))
            # nothing in the page after all that points at the network
            links = page.evaluate("""() => [...document.querySelectorAll('[src],[href]')]
                .map(e => e.getAttribute('src') || e.getAttribute('href'))
                .filter(u => /^\\s*(https?:)?\\/\\//i.test(u))""")
        finally:
            browser.close()
    assert links == []
    assert errors == [] and remote == []
    assert (art / "report_replay.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_rerun_keeps_what_it_does_not_write(tmp_path: Path) -> None:
    """``--no-figures`` and ``--outputs`` rewrite only what they name: an older run's figures
    and CSV stay; ``--figure-format svg`` writes SVG figures; the comparison figure is there."""
    rows = (ROOT / "scenarios" / "thesis.csv").read_text(encoding="utf-8").splitlines()
    thesis = tmp_path / "thesis.csv"  # case 7.6.1's first 200 s: what is written is the same
    thesis.write_text(rows[0] + ",t_end\n" + [r for r in rows if r.startswith("7.6.1,")][0]
                      + ",200\n", encoding="utf-8")
    out = tmp_path / "out"
    assert main(["run", str(thesis), "--case", "7.6.1", "--out", str(out), "--no-progress",
                 "--outputs", "parquet,csv,figures"]) == 0
    case = out / "7.6.1"
    figs = sorted(p.name for p in (case / "figures").iterdir())
    csv = (case / "timeseries.csv").read_bytes()
    assert not (out / "report.html").exists() and (out / "comparison.png").is_file()
    assert main(["run", str(thesis), "--case", "7.6.1", "--out", str(out), "--no-progress",
                 "--no-figures", "--outputs", "parquet"]) == 0
    assert sorted(p.name for p in (case / "figures").iterdir()) == figs
    assert (case / "timeseries.csv").read_bytes() == csv
    assert main(["run", str(thesis), "--case", "7.6.1", "--out", str(out), "--no-progress",
                 "--figure-format", "svg", "--outputs", "figures"]) == 0
    assert sorted(p.suffix for p in (case / "figures").iterdir()) == [".svg"] * len(figs)


def test_the_csv_holds_ten_significant_digits_of_the_parquet(tmp_path: Path) -> None:
    import numpy as np
    import pandas as pd

    out = tmp_path / "out"
    assert main(["run", str(ROOT / "scenarios" / "thesis.csv"), "--case", "7.5.1", "--out",
                 str(out), "--no-progress", "--outputs", "parquet,csv"]) == 0
    pq = pd.read_parquet(out / "7.5.1" / "timeseries.parquet").reset_index()
    csv = pd.read_csv(out / "7.5.1" / "timeseries.csv")
    assert list(csv.columns) == list(pq.columns)
    a, b = csv.to_numpy(dtype=float), pq.to_numpy(dtype=float)
    np.testing.assert_allclose(a, b, rtol=6e-10, atol=1e-300)
    assert not np.array_equal(a, b)  # rounded, not the 17 digits


def test_an_unknown_output_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["run", str(ROOT / "scenarios" / "thesis.csv"), "--out", str(tmp_path / "o"),
                 "--outputs", "parquet,pictures"]) == 2
    assert capsys.readouterr().err.strip() == (
        "shipcosim: error: --outputs 'parquet,pictures': unknown output 'pictures' (choose "
        "from parquet, csv, figures, report)")
    assert not (tmp_path / "o").exists()


def test_compare_draws_two_runs_of_an_encounter_side_by_side(
        report: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from scenarios import compare

    runs = report.parent
    out = tmp_path / "pair.png"
    assert compare.main([str(runs / "imazu_1"), str(runs / "imazu_1"), str(out),
                         "--titles", "a", "b"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a case without targets, or a folder that is no case folder: one line, exit 2
    assert compare.main([str(runs / "7.3.1"), str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err.strip().endswith("the case has no targets")
    assert compare.main([str(tmp_path), str(tmp_path / "y.png")]) == 2
    assert "no timeseries.parquet" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "y.png").exists()


def test_every_case_folder_holds_its_figures_and_replay(report: Path) -> None:
    """The two-case run drew its figures and replays in worker processes (the pool), the
    one-case run in the process itself: both hold all of them."""
    import json

    from scenarios.report import FIGURES

    for cid in ("imazu_1", "7.3.1", "7.3.1-ship"):
        case = report.parent / cid
        assert sorted(p.stem for p in (case / "figures").iterdir()) == sorted(FIGURES), cid
        item = json.loads((case / "replay.json").read_text(encoding="utf-8"))
        names = json.dumps(item)
        assert f"slider-{cid}" in names and f"clearance-{cid}" in names, cid


def test_a_report_of_folders_without_a_replay_makes_it_from_the_time_series(
        report: Path, tmp_path: Path) -> None:
    """A case folder without ``replay.json`` (an older version, ``--outputs`` without
    ``report``) still gets its replay, made from its time series, the same as the kept one."""
    import json
    import re

    from scenarios.report import write_report_file

    out = tmp_path / "copy"
    shutil.copytree(report.parent, out)
    kept = json.loads((out / "7.3.1" / "replay.json").read_text(encoding="utf-8"))
    (out / "7.3.1" / "replay.json").unlink()
    html = write_report_file(out).read_text(encoding="utf-8")
    items = json.loads(re.search(r'id="shipcosim-items">(.*?)</script>', html, re.S)[1])
    cases = [d for d in out.iterdir() if d.is_dir()]
    assert len(cases) == 4
    assert sorted(items) == sorted([f"replay-{k}" for k in range(len(cases))] + ["summary"])

    def shape(item: dict) -> list[str]:  # the models of the item, ids aside
        return sorted(re.findall(r'"name": "([A-Za-z]+)"', json.dumps(item["doc"])))

    made = [v for k, v in items.items() if "slider-7.3.1\"" in json.dumps(v)]
    assert len(made) == 1 and shape(made[0]) == shape(kept)


def test_a_figure_drawn_again_is_the_figure_drawn_first(tmp_path: Path,
                                                        thesis_results: dict) -> None:
    """Figures are made once per process and cleared for the next case: nothing of a case
    with targets (legends, texts, aspect, limits, colours) is left in the next one's."""
    from scenarios import figures as rp
    from scenarios.scenario import load, run_scenario

    imazu = {s.id: s for s in load(ROOT / "scenarios" / "imazu.csv")}
    # the first 600 s of a case with targets: their legends, texts and colours are drawn
    b5 = imazu["imazu_5"]
    a, b = thesis_results["7.3.1"], run_scenario(replace(b5, opts=b5.opts | {"t_end": 600.0}))
    rp._DRAWN.clear()
    fresh = {p.name: p.read_bytes() for p in rp.plot_case(a, tmp_path / "fresh")}
    rp.plot_case(b, tmp_path / "b")
    again = {p.name: p.read_bytes() for p in rp.plot_case(a, tmp_path / "again")}
    assert sorted(fresh) == sorted(f"{n}.png" for n in rp.FIGURES)
    assert [n for n in fresh if fresh[n] != again[n]] == []


def test_the_workers_draw_from_the_thinned_rows_the_figures_of_the_whole_series(
        tmp_path: Path, thesis_results: dict, report: Path) -> None:
    """A run of two cases sends its workers the thinned rows only (every column's extremes
    kept): each figure is byte for byte the one drawn in-process from the whole series (the
    same case run by the shared fixture: the same series, bit for bit)."""
    from scenarios import figures as rp

    # ``report`` ran 7.3.1 and 7.3.1-ship in one ``run``: its workers drew their figures
    rp._DRAWN.clear()
    paths = rp.plot_case(thesis_results["7.3.1"], tmp_path / "fresh")
    assert len(paths) == len(rp.FIGURES)
    assert [p.name for p in paths
            if p.read_bytes() != (report.parent / "7.3.1" / "figures" / p.name).read_bytes()
            ] == []
