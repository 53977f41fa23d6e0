"""``DIR/report.html``: one self-contained page per run (no network needed to open it), made
with Bokeh (``docs/outputs.md``).

* the summary table of every case in the folder, sortable by any column;
* links to the cases, then per case a section with an interactive **replay** of the
  encounter: a time slider and a play button move the VS, the ship's outline, the targets
  with their circles and the static obstacle along their tracks, with the clearances at that
  instant written beside it; and every figure of the case, embedded.

The replay's data are each case's time series thinned to at most :data:`FRAMES` instants.
Each replay is a Bokeh JSON item made when its case is written (in the worker process that
draws its figures) and kept in the case folder as ``replay.json``; the page is rebuilt from
the case folders present, like ``summary.csv``, and only assembles them.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from scenarios.outputs import REPLAY

#: the Bokeh bundles the page inlines: not MathJax, whose provider would be the only code on
#: the page able to ask the network for a script (the page typesets no TeX)
BOKEH_BUNDLES = ["bokeh", "bokeh-gl", "bokeh-widgets", "bokeh-tables"]
#: at most this many instants per case in the replay
FRAMES = 600
_COLOURS = ("#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")
#: the summary columns the table shows first (the others follow)
_FIRST = ("id", "stop_reason", "t_end", "min_clearance_vs", "min_clearance_os",
          "min_clearance_vs_certified", "infeasible_steps", "max_abs_tau_X", "max_abs_tau_Y",
          "max_abs_tau_N", "targets", "colreg_violations", "ship_filter_active_steps")


def _outline(L: float, B: float) -> tuple[np.ndarray, np.ndarray]:
    """A ship outline in body coordinates (bow at +L/2), as (forward, starboard)."""
    f = np.array([L / 2, L / 4, -L / 2, -L / 2, L / 4, L / 2])
    s = np.array([0.0, B / 2, B / 2, -B / 2, -B / 2, 0.0])
    return f, s


def _targets(df: pd.DataFrame) -> list[str]:
    return [c[len("clearance_vs_"):] for c in df.columns if c.startswith("clearance_vs_")]


def replay_frames(df: pd.DataFrame) -> pd.DataFrame:
    """The rows a replay shows: at most :data:`FRAMES`, evenly spaced, first and last kept
    (a frame of these rows is its own replay frames)."""
    k = np.unique(np.linspace(0, len(df) - 1, min(FRAMES, len(df))).round().astype(int))
    return df.iloc[k]


def replay_series(d: pd.DataFrame, names: Sequence[str]) -> dict[str, np.ndarray]:
    """The replay's data by key: ``t``, the VS's and the own ship's columns, and per target
    ``tgt_<name>_x``, ``_y``, ``_os``, ``_vs`` (its position and the two clearances to it):
    a target's keys all start with ``tgt_``, so no target name (``vs``, ``os``, ``t``) can
    overwrite the own ship's or another target's.  Numpy columns: Bokeh sends them as
    binary arrays, not JSON lists (the report's time)."""
    series: dict[str, np.ndarray] = {
        "t": d.index.to_numpy(), **{c: d[c].to_numpy(dtype=float) for c in (
            "vs_x", "vs_y", "os_x", "os_y", "os_psi", "os_clearance", "vs_clearance")}}
    for n in names:
        series[f"tgt_{n}_x"] = d[f"tgt_{n}_x"].to_numpy(dtype=float)
        series[f"tgt_{n}_y"] = d[f"tgt_{n}_y"].to_numpy(dtype=float)
        series[f"tgt_{n}_os"] = d[f"clearance_os_{n}"].to_numpy(dtype=float)
        series[f"tgt_{n}_vs"] = d[f"clearance_vs_{n}"].to_numpy(dtype=float)
    return series


#: the replay's frame update: moves the VS, the ship's outline and the targets to frame k
_UPDATE_JS = """
const D = d.data, k = Math.min(slider.value, D.t.length - 1);
vs.data = {x: [D.vs_y[k]], y: [D.vs_x[k]]};
const c = Math.cos(D.os_psi[k]), sn = Math.sin(D.os_psi[k]);
ship.data = {x: f.map((fi, i) => D.os_y[k] + sn * fi + c * s[i]),
             y: f.map((fi, i) => D.os_x[k] + c * fi - sn * s[i])};
if (names.length) {
  tg.data = {x: names.map(n => D['tgt_' + n + '_y'][k]),
             y: names.map(n => D['tgt_' + n + '_x'][k]),
             r: tg.data.r, c: tg.data.c};
}
let html = '<b>t = ' + D.t[k].toFixed(1) + ' s</b> &nbsp; clearance VS '
  + D.vs_clearance[k].toFixed(1) + ' m, own ship ' + D.os_clearance[k].toFixed(1) + ' m';
for (const n of names)
  html += '<br>' + n + ': own ship ' + D['tgt_' + n + '_os'][k].toFixed(1) + ' m, VS '
    + D['tgt_' + n + '_vs'][k].toFixed(1) + ' m';
text.text = html;
"""
#: the play button: one frame every 40 ms until the end, a second press pauses
_PLAY_JS = """
if (button.tags.length) { clearInterval(button.tags[0]); button.tags = [];
                          button.label = '► Play'; return; }
button.label = '❚❚ Pause';
const id = setInterval(() => {
  if (slider.value >= slider.end) { clearInterval(id); button.tags = [];
                                    button.label = '► Play'; return; }
  slider.value = slider.value + 1; }, 40);
button.tags = [id];
"""


def _replay(case: str, df: pd.DataFrame, obstacle: tuple[float, float, float] | None,
            radii: dict[str, float], dims: tuple[float, float]):
    """The replay of one case: a plot with the tracks and the moving glyphs, a slider, a play
    button and a text of the clearances; its layout."""
    from bokeh.layouts import column, row

    d = replay_frames(df)
    names = _targets(df)
    series = replay_series(d, names)
    fig, moving = _replay_figure(case, d, obstacle, radii, dims, names, series)
    slider, button, text = _replay_controls(case, d.index.to_numpy(), series, moving, names)
    return column(fig, row(button, slider), text)


def _replay_figure(case: str, d: pd.DataFrame, obstacle: tuple[float, float, float] | None,
                   radii: dict[str, float], dims: tuple[float, float], names: list[str],
                   series: dict[str, np.ndarray]) -> tuple[Any, dict[str, Any]]:
    """The replay's plot (tracks, obstacle, the glyphs at frame 0) and its moving sources:
    ``vs``, ``ship`` (with the outline ``f``, ``s``) and ``tg``."""
    from bokeh.models import ColumnDataSource
    from bokeh.plotting import figure

    fig = figure(title=f"{case}: replay", match_aspect=True, width=620, height=620,
                 x_axis_label="East y [m]", y_axis_label="North x [m]",
                 tools="pan,wheel_zoom,box_zoom,reset,save")
    if obstacle is not None:
        ox, oy, r = obstacle
        fig.circle(x=[oy], y=[ox], radius=r, fill_color="#cccccc", line_color="black",
                   legend_label="obstacle")
    fig.line(d["vs_y"].to_numpy(), d["vs_x"].to_numpy(), color="#1f77b4", legend_label="VS")
    fig.line(d["os_y"].to_numpy(), d["os_x"].to_numpy(), color="#ff7f0e", line_dash="dashed",
             legend_label="own ship")
    vs_now = ColumnDataSource(data={"x": [float(d["vs_y"].iloc[0])],
                                    "y": [float(d["vs_x"].iloc[0])]})
    fig.scatter("x", "y", source=vs_now, size=9, color="#1f77b4")
    f, s = _outline(*dims)
    psi0 = float(d["os_psi"].iloc[0])
    c, sn = math.cos(psi0), math.sin(psi0)
    ship = ColumnDataSource(data={
        "x": (float(d["os_y"].iloc[0]) + sn * f + c * s).tolist(),
        "y": (float(d["os_x"].iloc[0]) + c * f - sn * s).tolist()})
    fig.patch("x", "y", source=ship, fill_color="#ff7f0e", fill_alpha=0.5, line_color="black",
              legend_label=f"ship {dims[0]:g} x {dims[1]:g} m")
    tg = ColumnDataSource(data={"x": [], "y": [], "r": [], "c": []})
    for i, n in enumerate(names):
        fig.line(d[f"tgt_{n}_y"].to_numpy(), d[f"tgt_{n}_x"].to_numpy(),
                 color=_COLOURS[i % len(_COLOURS)], legend_label=n)
    if names:
        tg.data = {"x": [float(series[f"tgt_{n}_y"][0]) for n in names],
                   "y": [float(series[f"tgt_{n}_x"][0]) for n in names],
                   "r": [radii.get(n, 0.0) for n in names],
                   "c": [_COLOURS[i % len(_COLOURS)] for i in range(len(names))]}
        fig.circle("x", "y", radius="r", source=tg, fill_alpha=0.15, fill_color="c",
                   line_color="c")
    fig.legend.location = "top_left"
    fig.legend.click_policy = "hide"
    return fig, {"vs": vs_now, "ship": ship, "tg": tg, "f": f.tolist(), "s": s.tolist()}


def _replay_controls(case: str, t: np.ndarray, series: dict[str, np.ndarray],
                     moving: dict[str, Any], names: list[str]) -> tuple[Any, Any, Any]:
    """The replay's slider, play button and clearance text, wired to the moving sources."""
    from bokeh.models import Button, ColumnDataSource, CustomJS, Div, Slider

    data = ColumnDataSource(data=series)
    # a case of one instant still gets a slider (Bokeh refuses start = end); the code
    # stays on the last frame
    slider = Slider(start=0, end=max(len(t) - 1, 1), value=0, step=1, title="frame",
                    width=620, name=f"slider-{case}")
    text = Div(text="", width=620, name=f"clearance-{case}", disable_math=True)
    button = Button(label="► Play", width=90, name=f"play-{case}")
    slider.js_on_change("value", CustomJS(
        args={"d": data, "text": text, "slider": slider, "names": names} | moving,
        code=_UPDATE_JS))
    button.js_on_event("button_click", CustomJS(args={"slider": slider, "button": button},
                                                code=_PLAY_JS))
    text.text = (f"<b>t = {t[0]:.1f} s</b> &nbsp; clearance VS "
                 f"{series['vs_clearance'][0]:.1f} m, own ship {series['os_clearance'][0]:.1f} m")
    return slider, button, text


def _figures(folder: Path) -> str:
    """The case's figures as images: only the files this project wrote there (the names its
    case marker lists; a folder of an older version: the figure names it drew), each as an
    ``<img>`` with a data URI (an SVG too: as an image it runs no script), every name
    escaped.  A PDF figure is named, not shown."""
    from scenarios.outputs import written_figures

    parts = []
    for p in written_figures(folder):
        name = html.escape(p.stem, quote=True)
        mime = {".png": "image/png", ".svg": "image/svg+xml"}.get(p.suffix)
        if mime is None:
            parts.append(f"<figure><figcaption>{html.escape(p.name)} (not shown)"
                         "</figcaption></figure>")
            continue
        b64 = base64.b64encode(p.read_bytes()).decode()
        parts.append(f'<figure><img alt="{name}" style="max-width:600px" '
                     f'src="data:{mime};base64,{b64}"><figcaption>{name}'
                     "</figcaption></figure>")
    return "".join(parts) or "<p>(no figures written for this case)</p>"


def json_in_html(value: object) -> str:
    """``value`` as JSON that can stand inside an HTML element: ``<``, ``>`` and ``&`` as
    JSON escapes, so that no string (a file name, an error message) can end the element,
    open a comment or a script, or name an entity."""
    return (json.dumps(value).replace("<", "\\u003c").replace(">", "\\u003e")
            .replace("&", "\\u0026"))


def _unique_ids() -> None:
    """Bokeh model ids unique across processes: the replays are made in forked workers, each
    with a copy of the same id counter, and embedded side by side in one page."""
    from bokeh.settings import settings

    settings.simple_ids = False


def replay_item(case: str, df: pd.DataFrame, obstacle: tuple[float, float, float] | None,
                radii: dict[str, float], dims: tuple[float, float]) -> dict[str, Any]:
    """The replay of one case as a Bokeh JSON item (``bokeh.embed.json_item``): made where the
    case's figures are drawn, kept in its folder as ``replay.json``, embedded in the page."""
    from bokeh.embed import json_item

    _unique_ids()
    return dict(json_item(_replay(case, df, obstacle, radii, dims)))


def write_replay(path: Path, case: str, df: pd.DataFrame,
                 obstacle: tuple[float, float, float] | None, radii: dict[str, float],
                 dims: tuple[float, float]) -> Path:
    """``path`` (a case's ``replay.json``) from its time series."""
    path.write_text(json.dumps(replay_item(case, df, obstacle, radii, dims)), encoding="utf-8")
    return path


def _item(cid: str, folder: Path, geometry: dict[str, Any]) -> dict[str, Any] | None:
    """A case's replay: its ``replay.json``, else made from its time series (a folder an
    older version or ``--outputs`` without ``report`` wrote); ``None`` when it has neither."""
    rp = folder / REPLAY
    if rp.is_file() and not rp.is_symlink():
        try:
            item = json.loads(rp.read_text(encoding="utf-8"))
            if isinstance(item, dict) and "doc" in item:
                return item
        except (OSError, ValueError):
            pass  # damaged: made again below
    ts = folder / "timeseries.parquet"
    if not ts.is_file():
        return None
    df = pd.read_parquet(ts)
    if not len(df):
        return None
    obstacle, radii, dims = geometry.get(cid, (None, {}, (100.0, 10.0)))
    return replay_item(cid, df, obstacle, radii, dims)


_STYLE = """body{font-family:sans-serif;margin:16px;max-width:1300px}
nav a{margin-right:12px} section{border-top:1px solid #bbb;margin-top:24px}
figure{display:inline-block;margin:6px;vertical-align:top} figcaption{font-size:12px}"""


def _summary_table(summary: pd.DataFrame) -> Any:
    """The sortable table of the summary, the leading columns first, texts as strings."""
    from bokeh.models import ColumnDataSource, DataTable, ScientificFormatter, TableColumn

    cols = [c for c in _FIRST if c in summary] + [c for c in summary if c not in _FIRST]
    shown = summary[cols].copy()
    for c in shown:
        if shown[c].dtype == object:
            shown[c] = shown[c].astype(str)

    def column_of(c: str) -> TableColumn:
        width = max(80, 8 * len(c))
        if shown[c].dtype.kind == "f":
            return TableColumn(field=c, title=c, width=width,
                               formatter=ScientificFormatter(precision=4))
        return TableColumn(field=c, title=c, width=width)

    return DataTable(source=ColumnDataSource(data={c: shown[c].tolist() for c in cols}),
                     name="summary", columns=[column_of(c) for c in cols], sortable=True,
                     width=1250, height=min(60 + 28 * len(shown), 500), index_position=None,
                     autosize_mode="none")


def write_report(root: Path, summary: pd.DataFrame, cases: Sequence[tuple[str, Path]],
                 geometry: dict[str, tuple[tuple[float, float, float] | None,
                                           dict[str, float], tuple[float, float]]],
                 out: Path) -> Path:
    """Write the report of ``summary`` (one row per case) with a section per case folder in
    ``cases`` (``(id, folder)``): its replay (its ``replay.json``, or made from its time
    series) and its figures; ``geometry`` gives per case the static obstacle, the targets'
    radii and the ship's length and beam.  The page is Bokeh's inline code, the items and one
    call per item to Bokeh's ``embed_item``.  Returns ``out``."""
    from bokeh.embed import json_item
    from bokeh.resources import Resources

    _unique_ids()
    items: dict[str, Any] = {"summary": json_item(_summary_table(summary))}
    nav, sections = [], []
    for k, (cid, folder) in enumerate(cases):
        item = _item(cid, folder, geometry)
        if item is None:
            continue
        items[f"replay-{k}"] = item
        name = html.escape(cid)
        nav.append(f'<a href="#case-{k}">{name}</a>')
        sections.append(f'<section id="case-{k}"><h2>{name}</h2><div id="replay-{k}"></div>'
                        f"{_figures(folder)}</section>")
    data = json_in_html(items)
    title = html.escape(f"shipcosim report: {root.name}")
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
{Resources(mode="inline", components=BOKEH_BUNDLES).render()}
<style>{_STYLE}</style></head>
<body><h1>shipcosim run: {html.escape(root.name)}</h1>
<p>{len(summary)} cases. Click a column of the table to sort; below it each case replays its
encounter (drag the slider or press play), then shows its figures.</p>
<div id="summary"></div>
<nav>{" ".join(nav)}</nav>
{"".join(sections)}
<script type="application/json" id="shipcosim-items">{data}</script>
<script>
const items = JSON.parse(document.getElementById("shipcosim-items").textContent);
for (const [id, item] of Object.entries(items)) Bokeh.embed.embed_item(item, id);
</script></body></html>
"""
    from cosim.files import atomic_write

    return atomic_write(out, lambda p: p.write_text(page, encoding="utf-8"))
