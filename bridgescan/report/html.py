"""The HTML inspection report: a summary, a table of defects with crops from their best views, and
plots of the trajectory, the coverage and the measurements. Self-contained: images are embedded."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from bridgescan.review.outputs import CLASS_COLORS, RegistrationOutputs
from flightlog import read_gray
from registration.config import ReliefConfig

_CSS = """body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse}
td,th{border:1px solid #ccc;padding:4px 8px;font-size:13px;vertical-align:middle}th{background:#eee}
.crack{color:#c0142c}.spalling{color:#d07000}img.crop{width:180px}figure{display:inline-block;margin:8px}"""


def _png(fig) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def _fmt(v, scale=1.0, digits=1) -> str:
    return "–" if v is None else f"{v * scale:.{digits}f}"


# a spall depth from fewer layers of heights than the relief asks by default, or seen by enough
# of them over less than this share of its extent, is marked for the engineer
FEW_DEPTH_LAYERS = ReliefConfig.model_fields["min_views"].default
LOW_DEPTH_COVERAGE = 0.5


def _depth_note(d: dict) -> str:
    """How a spall's depth was measured: source, layers behind its median cell and the share of
    its extent they saw ("few views" where that is thin), e.g. "(sweep, 8 layers, 92% seen)"."""
    if not d.get("depth_source"):
        return ""
    parts = [html.escape(d["depth_source"])]
    layers, cov = d.get("depth_layers"), d.get("depth_coverage")
    if layers is not None:
        parts.append(f"{layers} layers")
    if cov is not None:
        parts.append(f"{cov:.0%} seen")
    note = "<br>(" + ", ".join(parts) + ")"
    if (layers is not None and layers < FEW_DEPTH_LAYERS) or (cov is not None and cov < LOW_DEPTH_COVERAGE):
        note += "<br><b>few views: read with care</b>"
    if d.get("depth_resolved") is False:
        note += "<br><b>narrower than the sweep resolves: depth and volume uncertain</b>"
    return note


def _edge_note(d: dict) -> str:
    """A defect the flight's coverage cuts (registration/coverage.py): its figures are lower bounds."""
    if not d.get("at_coverage_edge"):
        return ""
    share = d.get("surroundings_mapped")
    seen = f", {share:.0%} of its surroundings mapped" if share is not None else ""
    return f"<br><b>at the coverage edge{seen}: a lower bound, fly it whole</b>"


def crop_of(o: RegistrationOutputs, d: dict, margin_px: int = 30) -> np.ndarray | None:
    """A BGR crop of the defect's best view with its outline drawn, or None."""
    import cv2

    if o.log is None or not d.get("best_views"):
        return None
    views = {v["index"]: v for v in o.views}
    v = views.get(d["best_views"][0])
    if v is None:
        return None
    stream = o.log.images("cam0")
    i = stream.index_of(int(v["t_ns"]))
    if i is None:
        return None
    cam = o.log.camera("cam0")
    img = cv2.cvtColor(read_gray(stream.path(i)), cv2.COLOR_GRAY2BGR)
    T_cam_world = np.linalg.inv(np.asarray(v["T_world_cam"]))
    pts = np.asarray(d.get("outline_world_m") or [d["centroid_world_m"]], float).reshape(-1, 3)
    p = pts @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    p = p[p[:, 2] > 0.05]
    if not len(p):
        return None
    px = cam.project(p)
    rgb = CLASS_COLORS.get(d["class"], (255, 255, 255))
    if len(px) >= 3:
        cv2.polylines(img, [np.round(px).astype(np.int32).reshape(-1, 1, 2)], True, rgb[::-1], 1, cv2.LINE_AA)
    x0, y0 = np.floor(px.min(0)).astype(int) - margin_px
    x1, y1 = np.ceil(px.max(0)).astype(int) + margin_px
    h, w = img.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    return img[y0:y1, x0:x1]


def _img_tag(bgr: np.ndarray | None) -> str:
    import cv2

    if bgr is None:
        return "–"
    ok, buf = cv2.imencode(".png", bgr)
    return (
        f'<img class="crop" src="data:image/png;base64,{base64.b64encode(buf.tobytes()).decode()}">'
        if ok
        else "–"
    )


def _plots(o: RegistrationOutputs) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    rng = np.random.default_rng(0)
    idx = rng.choice(len(o.map_xyz), min(len(o.map_xyz), 60000), replace=False) if len(o.map_xyz) else []
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.scatter(o.map_xyz[idx, 0], o.map_xyz[idx, 1], s=0.3, c="0.6", label="map")
    cams = np.array([np.asarray(v["T_world_cam"])[:3, 3] for v in o.views]).reshape(-1, 3)
    path = o.traj.p_world_body if o.traj is not None else cams
    if len(path):
        ax.plot(path[:, 0], path[:, 1], "-", color="tab:blue", lw=1, label="trajectory")
    for d in o.defects:
        c = np.asarray(CLASS_COLORS[d["class"]]) / 255
        ax.plot(*d["centroid_world_m"][:2], "o", color=c, ms=5)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("trajectory, map and defects (top view)")
    out.append(("Trajectory", _png(fig)))

    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    views = o.map_views
    axs[0].hist(
        views, bins=np.arange(0, max(int(views.max()) if len(views) else 1, 1) + 2) - 0.5, color="tab:green"
    )
    axs[0].set_xlabel("views per surface cell")
    axs[0].set_ylabel("cells")
    axs[0].set_title(
        f"coverage: {np.mean(views >= 2) * 100:.0f}% of cells seen in >= 2 views" if len(views) else ""
    )
    sc = axs[1].scatter(o.map_xyz[idx, 1], o.map_xyz[idx, 2], s=0.3, c=views[idx], cmap="viridis")
    axs[1].set_xlabel("north (m)")
    axs[1].set_ylabel("up (m)")
    axs[1].set_aspect("equal")
    fig.colorbar(sc, ax=axs[1], label="views")
    out.append(("Coverage", _png(fig)))

    spalls = [d for d in o.defects if d["class"] == "spalling"]
    cracks = [d for d in o.defects if d["class"] == "crack"]
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    if spalls:
        a = np.array([d["area_m2"] * 1e4 for d in spalls])
        dep = np.array([(d["max_depth_m"] or 0) * 1e3 for d in spalls])
        axs[0].scatter(a, dep, color=np.asarray(CLASS_COLORS["spalling"]) / 255)
        for d, x, y in zip(spalls, a, dep, strict=True):
            axs[0].annotate(d["id"], (x, y), fontsize=7)
    axs[0].set_xlabel("spall area (cm²)")
    axs[0].set_ylabel("max depth (mm)")
    axs[0].set_title("spalling")
    if cracks:
        ln = np.array([d["length_m"] or 0 for d in cracks])
        wd = np.array([(d["max_width_m"] or 0) * 1e3 for d in cracks])
        axs[1].scatter(ln, wd, color=np.asarray(CLASS_COLORS["crack"]) / 255)
        for d, x, y in zip(cracks, ln, wd, strict=True):
            axs[1].annotate(d["id"], (x, y), fontsize=7)
    axs[1].set_xlabel("crack length (m)")
    axs[1].set_ylabel("max width (mm)")
    axs[1].set_title("cracks")
    out.append(("Measurements", _png(fig)))
    return out


def _world_frame(a: dict | None) -> str:
    """How the map's world frame was tied to local ENU (registration.json `world_alignment`)."""
    if not a:
        return "as given by the trajectory"
    if a.get("source") == "telemetry":
        sig = a.get("sigma_xyz_m") or [None] * 3
        sy = a.get("sigma_yaw_rad")
        return html.escape(
            f"from telemetry ({a.get('dof')} DoF, yaw from {a.get('yaw_source')}): yaw sigma "
            f"{_fmt(sy, 57.29578, 2)} deg, position sigma "
            f"{' / '.join(_fmt(x, 1, 2) for x in sig)} m (E/N/U), "
            f"residual RMS {_fmt(a.get('rms_m'), 1, 2)} m; "
            f"{a.get('note', '')}"
        )
    return html.escape(f"{a.get('source')}: {a.get('note', '')}")


def _steps_table(steps: list[dict]) -> str:
    """Depth steps the geometric detector found away from the classified defects."""
    if not steps:
        return ""
    rows = "".join(
        f"<tr><td>{html.escape(g['id'])}</td><td>{_fmt(g.get('step_m'), 1e3)}</td>"
        f"<td>{_fmt(g.get('length_m'), 100)}</td><td>{g.get('views')}</td>"
        f"<td>{', '.join(f'{x:.2f}' for x in g['centroid_world_m'])}</td></tr>"
        for g in steps
    )
    return (
        "<h2>Depth steps (geometric detector, not classified)</h2><table><tr><th>id</th>"
        "<th>step (mm)</th><th>length (cm)</th><th>views</th><th>position (ENU, m)</th></tr>"
        f"{rows}</table>"
    )


def write_report(o: RegistrationOutputs, path: Path | str | None = None) -> Path:
    """Write OUT/report.html (or `path`)."""
    path = Path(path) if path else o.folder / "report.html"
    s = o.summary
    n_sp = sum(d["class"] == "spalling" for d in o.defects)
    n_cr = sum(d["class"] == "crack" for d in o.defects)
    anchor = s.get("anchor") or {}
    rows = []
    for d in o.defects:
        rows.append(
            f"<tr class='{d['class']}'><td>{html.escape(d['id'])}</td><td>{d['class']}</td>"
            f"<td>{_fmt(d.get('lat_deg'), 1, 7)}, {_fmt(d.get('lon_deg'), 1, 7)}<br>"
            f"({', '.join(f'{x:.2f}' for x in d['centroid_world_m'])}) m</td>"
            f"<td>{_fmt(d['area_m2'], 1e4)}{_edge_note(d)}</td><td>{_fmt(d['extent_m'], 100)}</td>"
            f"<td>{_fmt(d.get('max_depth_m'), 1e3)} / {_fmt(d.get('mean_depth_m'), 1e3)}"
            f"{_depth_note(d)}</td>"
            f"<td>{_fmt(d.get('volume_m3'), 1e6)}</td><td>{_fmt(d.get('length_m'), 1, 2)}</td>"
            f"<td>{_fmt(d.get('max_width_m'), 1e3)} / {_fmt(d.get('mean_width_m'), 1e3)}</td>"
            f"<td>{_fmt(d['confidence'], 1, 2)}</td><td>{d['views']}</td>"
            f"<td>{_fmt(d.get('gsd_m_per_px'), 1e3)}</td>"
            f"<td>{_img_tag(crop_of(o, d))}</td></tr>"
        )
    plots = "".join(
        f"<figure><img src='data:image/png;base64,{b}'><figcaption>{t}</figcaption></figure>"
        for t, b in _plots(o)
    )
    times = s.get("times_s_per_frame", {})
    doc = f"""<!DOCTYPE html><html><head><meta charset="utf-8"><title>bridgescan inspection report</title>
<style>{_CSS}</style></head><body>
<h1>Inspection report</h1>
<h2>Summary</h2>
<ul><li>flight log: {html.escape(str(s.get("log")))}</li>
<li>frames registered: {s.get("frames")} (skipped outside the trajectory: {s.get("skipped_frames", 0)})</li>
<li>defect evidence: {html.escape(str(s.get("evidence")))}</li>
<li>map: {s["map"]["cells"]} surface cells, {s["map"]["area_m2"]:.2f} m² of surface</li>
<li>defects: {n_sp} spalling, {n_cr} cracks</li>
<li>geodetic anchor: {_fmt(anchor.get("lat_deg"), 1, 7)}, {_fmt(anchor.get("lon_deg"), 1, 7)},
{_fmt(anchor.get("alt_m"), 1, 1)} m ({html.escape(str(anchor.get("source")))})</li>
<li>world frame: {_world_frame(s.get("world_alignment"))}</li>
<li>time per frame: depth {times.get("depth", 0):.2f} s, fusion {times.get("fusion", 0):.2f} s,
defects {times.get("defects", 0):.2f} s</li></ul>
<h2>Defects</h2>
<table><tr><th>id</th><th>class</th><th>position (WGS84; ENU)</th><th>area (cm²)</th><th>extent (cm)</th>
<th>depth max / mean (mm)</th><th>volume (cm³)</th><th>length (m)</th><th>width max / mean (mm)</th>
<th>confidence</th><th>views</th><th>GSD (mm/px)</th><th>best view</th></tr>
{"".join(rows)}</table>
{_steps_table(s.get("depth_steps") or [])}
<h2>Plots</h2>{plots}
<p>Files: map.ply, defects.geojson, defects.csv, inspection.rrd
(open with <code>bridgescan review</code>).</p>
</body></html>"""
    path.write_text(doc)
    return path
