"""The inspection report of a recorded flight: one self-contained HTML page and its PNGs.

``uam-eval --bag B --report DIR`` writes ``DIR/index.html`` (every figure embedded as a
``data:`` URI, so the page travels alone) and the same figures as ``DIR/*.png``:

- ``report_surface.png``: the surface seen along its normal, the tool tip's path coloured
  by the contact force, the reference path, the tag, and the stretches where contact was
  lost or the force left h* +- ``FORCE_BAND_N`` (circled);
- ``report_force.png``: the contact force against h* and its band over time, the modes and
  those stretches shaded;
- ``report_modes.png``: the mode timeline; the page lists every transition's reason;
- ``scene_3d.png``: the 3D scene (``uam_sim.eval.scene_plot``);
- the table of the flight's RMSE / STD against the paper's Table II row.

The stretches (:func:`stretches`) are judged while SLIDING, where the force should hold h*:
``contact lost`` below the mission's ``f_detect_n``, ``above band`` / ``below band``
outside h* +- 1 N.
"""

import base64
from dataclasses import dataclass
import html
import os
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from uam_common.modes import Mode  # noqa: E402

from .metrics import COLUMNS, LABELS  # noqa: E402
from .scene_plot import h_z_of, surface_geometry, write_scene_3d  # noqa: E402

FORCE_BAND_N = 1.0
LOST, ABOVE, BELOW = 'contact lost', 'above band', 'below band'
MODE_COLORS = {Mode.IDLE: '#bbbbbb', Mode.POSITIONING: '#6baed6', Mode.CONTACT: '#fd8d3c',
               Mode.SLIDING: '#31a354', Mode.RETREAT: '#9e9ac8', Mode.HOLD: '#e7ba52',
               Mode.HANDOVER: '#d62728', Mode.DONE: '#636363', Mode.TEACH: '#8c6d31'}


@dataclass(frozen=True)
class Stretch:
    """A stretch of the slide with the force out of its band: ``kind``, times (s), force."""

    kind: str
    t0_s: float
    t1_s: float
    extreme_n: float      # the lowest force (lost, below) or the highest (above), N
    i0: int
    i1: int

    @property
    def duration_s(self) -> float:
        """Return the stretch's length, s."""
        return self.t1_s - self.t0_s


def classify(h_z: float, h_star_n: float, f_contact_n: float,
             band_n: float = FORCE_BAND_N) -> Optional[str]:
    """Return the stretch kind of one force sample (N), or None inside the band."""
    if not np.isfinite(h_z) or h_z < f_contact_n:
        return LOST
    if h_z > h_star_n + band_n:
        return ABOVE
    if h_z < h_star_n - band_n:
        return BELOW
    return None


def stretches(t_s: Sequence[float], mode: Sequence[str], h_z: Sequence[float],
              h_star_n: float, f_contact_n: float, band_n: float = FORCE_BAND_N,
              modes: Tuple[str, ...] = (Mode.SLIDING,)) -> List[Stretch]:
    """Return the stretches of consecutive samples in ``modes`` that share a kind."""
    out: List[Stretch] = []
    cur: Optional[Tuple[str, int]] = None
    t = np.asarray(t_s, dtype=float)
    h = np.asarray(h_z, dtype=float)

    def close(kind: str, i0: int, i1: int) -> None:
        seg = h[i0:i1 + 1]
        seg = seg[np.isfinite(seg)]
        ext = float('nan') if not len(seg) else float(seg.max() if kind == ABOVE
                                                      else seg.min())
        out.append(Stretch(kind, float(t[i0]), float(t[i1]), ext, i0, i1))

    for i in range(len(t)):
        kind = classify(h[i], h_star_n, f_contact_n, band_n) if mode[i] in modes else None
        if cur is not None and kind != cur[0]:
            close(cur[0], cur[1], i - 1)
            cur = None
        if kind is not None and cur is None:
            cur = (kind, i)
    if cur is not None:
        close(cur[0], cur[1], len(t) - 1)
    return out


def _save(fig, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def surface_figure(a: Mapping[str, np.ndarray], scn, found: Sequence[Stretch], path: str,
                   h_star_n: float, f_contact_n: float) -> str:
    """Write the path on the surface (plane coordinates), coloured by the force."""
    from uam_sim.world.scene import reference_path_w
    origin, R = surface_geometry(scn)
    s = scn.plant.surface
    tool = np.asarray(a['tool_w'], dtype=float)
    uv = (tool - origin) @ R[:, :2]
    h = h_z_of(a)
    ref = (reference_path_w(scn.mission.trajectory, scn.tag_center_w, scn.R_v, s.point_w,
                            s.normal_w) - origin) @ R[:, :2]
    tag_R = np.asarray(scn.tag_R_w)
    ts = scn.camera.tag_size_m / 2
    sq = np.array([[-ts, -ts], [ts, -ts], [ts, ts], [-ts, ts], [-ts, -ts]])
    tag = (np.asarray(scn.tag_center_w) + sq @ tag_R[:, :2].T - origin) @ R[:, :2]
    fig, ax = plt.subplots(figsize=(7.0, 5.6))
    ax.fill(tag[:, 0] * 100, tag[:, 1] * 100, color='k', alpha=0.85, label='tag')
    ax.plot(ref[:, 0] * 100, ref[:, 1] * 100, '--', color='#e6b800', lw=1.5,
            label='reference path')
    touch = np.isfinite(h) & (h >= f_contact_n)
    ax.plot(uv[~touch, 0] * 100, uv[~touch, 1] * 100, '.', color='0.7', ms=2,
            label='no contact')
    sc = ax.scatter(uv[touch, 0] * 100, uv[touch, 1] * 100, c=h[touch], s=5, cmap='viridis',
                    vmin=max(0.0, h_star_n - 2.5), vmax=h_star_n + 2.5, label='in contact')
    fig.colorbar(sc, ax=ax, label='contact force h_z [N]')
    for k, st in enumerate(found):
        seg = uv[st.i0:st.i1 + 1] * 100
        ax.plot(seg[:, 0], seg[:, 1], 'o', mfc='none', ms=9,
                color='#d62728' if st.kind != LOST else 'k',
                label='out of band / lost' if k == 0 else None)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('along the surface, x_s [cm]')
    ax.set_ylabel('along the surface, y_s [cm]')
    ax.set_title('The path flown on the surface, coloured by the contact force')
    ax.legend(fontsize=7, loc='best')
    return _save(fig, path)


def _shade_modes(ax, transitions: Sequence[Tuple[float, str, str]], t_end: float,
                 alpha: float = 0.18) -> None:
    for k, (t, m, _) in enumerate(transitions):
        t1 = transitions[k + 1][0] if k + 1 < len(transitions) else t_end
        ax.axvspan(t, t1, color=MODE_COLORS.get(m, '#cccccc'), alpha=alpha, lw=0)


def force_figure(a: Mapping[str, np.ndarray], transitions, found: Sequence[Stretch],
                 path: str, h_star_n: float) -> str:
    """Write the contact force against h* +- the band over time, stretches shaded."""
    t = np.asarray(a['t_s'], dtype=float)
    h = h_z_of(a)
    fig, ax = plt.subplots(figsize=(9.0, 3.6))
    _shade_modes(ax, transitions, float(t[-1]) if len(t) else 0.0)
    ax.plot(t, h, lw=0.8, color='#1f77b4', label='h_z')
    ax.axhline(h_star_n, color='k', ls='--', lw=0.8, label='h*')
    ax.axhspan(h_star_n - FORCE_BAND_N, h_star_n + FORCE_BAND_N, color='k', alpha=0.06,
               label=f'h* +- {FORCE_BAND_N:g} N')
    for k, st in enumerate(found):
        ax.axvspan(st.t0_s, max(st.t1_s, st.t0_s + 0.02), color='#d62728', alpha=0.35,
                   lw=0, label='out of band / lost' if k == 0 else None)
    ax.set_xlabel('t [s] (from the first image_moments stamp)')
    ax.set_ylabel('contact force [N]')
    ax.set_title('Contact force (background: the modes)')
    ax.legend(fontsize=7, loc='upper left')
    return _save(fig, path)


def modes_figure(transitions: Sequence[Tuple[float, str, str]], t_end: float,
                 path: str) -> str:
    """Write the mode timeline (one coloured bar per stay)."""
    fig, ax = plt.subplots(figsize=(9.0, 1.6))
    for k, (t, m, _) in enumerate(transitions):
        t1 = transitions[k + 1][0] if k + 1 < len(transitions) else max(t_end, t)
        ax.broken_barh([(t, max(t1 - t, 1e-3))], (0, 1), color=MODE_COLORS.get(m, '#cccccc'))
        if t1 - t > 0.04 * max(t_end, 1e-3):
            ax.text((t + t1) / 2, 0.5, m, ha='center', va='center', fontsize=8)
    ax.set_yticks([])
    ax.set_xlim(min([0.0] + [t for t, _, _ in transitions]), max(t_end, 1e-3))
    ax.set_xlabel('t [s]')
    ax.set_title('Modes')
    return _save(fig, path)


def _img(path: str, alt: str) -> str:
    with open(path, 'rb') as f:
        data = base64.b64encode(f.read()).decode('ascii')
    return (f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'
            f'<figcaption>{html.escape(alt)}</figcaption></figure>')


def _cell(metrics: Mapping[str, object], c: str) -> str:
    v = metrics.get(c)
    if isinstance(v, Mapping):
        return f'{v["rmse"]:.4f} / {v["std"]:.4f}'
    if isinstance(v, (tuple, list)):
        return f'{v[0]:.4f} / {v[1]:.4f}'
    return '-'


CAPTION_SURFACE = ('The path flown on the surface, coloured by the contact force (circles: out '
                   'of band or contact lost)')
CAPTION_SCENE = 'The 3D scene: surface, tag, reference path, path flown, force arrows'
CSS = """body{font-family:sans-serif;margin:24px;max-width:1100px;color:#222}
h1{font-size:22px}h2{font-size:17px;margin-top:28px;border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #bbb;padding:3px 8px}
th{background:#eee}figure{margin:8px 0}img{max-width:100%}figcaption{font-size:12px;color:#555}
.ok{color:#1a7f37;font-weight:bold}.bad{color:#b42318;font-weight:bold}
.grid{display:flex;flex-wrap:wrap;gap:12px}.grid figure{flex:1 1 480px}"""


def write_report(out_dir: str, bag: str, scn, a: Mapping[str, np.ndarray],
                 transitions: Sequence[Tuple[float, str, str]],
                 metrics: Optional[Mapping[str, object]],
                 paper: Optional[Mapping[str, Tuple[float, float]]]) -> Dict[str, object]:
    """Write ``out_dir/index.html`` and its PNGs; return a summary (paths, figures).

    ``metrics`` may be None (no steady sliding window): the table says so.
    """
    os.makedirs(out_dir, exist_ok=True)
    h_star = float(np.asarray(scn.controller.get('h_star', [0, 0, 5.0]))[2])
    from uam_sim.world.scenario_control import mission_config
    f_contact = float(mission_config(scn).f_detect_n)
    t = np.asarray(a['t_s'], dtype=float)
    mode = np.asarray(a['mode'])
    h = h_z_of(a)
    found = stretches(t, mode, h, h_star, f_contact)
    t_end = float(t[-1]) if len(t) else 0.0
    paths = {
        'surface': surface_figure(a, scn, found, os.path.join(out_dir, 'report_surface.png'),
                                  h_star, f_contact),
        'force': force_figure(a, transitions, found, os.path.join(out_dir, 'report_force.png'),
                              h_star),
        'modes': modes_figure(transitions, t_end, os.path.join(out_dir, 'report_modes.png')),
        'scene': write_scene_3d(a, scn, os.path.join(out_dir, 'scene_3d.png')),
    }
    sliding = mode == Mode.SLIDING
    n_slide = int(sliding.sum())
    in_band = int(sum(1 for i in np.flatnonzero(sliding)
                      if classify(h[i], h_star, f_contact) is None))
    slide_s = float(t[sliding][-1] - t[sliding][0]) if n_slide else 0.0
    share = in_band / n_slide if n_slide else float('nan')
    final = transitions[-1][1] if transitions else Mode.IDLE
    verdict = (n_slide > 0 and not found)
    rows = []
    for st in found:
        rows.append(f'<tr><td>{html.escape(st.kind)}</td><td>{st.t0_s:.2f}</td>'
                    f'<td>{st.t1_s:.2f}</td><td>{st.duration_s:.2f}</td>'
                    f'<td>{st.extreme_n:.2f}</td></tr>')
    stretch_html = ('<table><tr><th>kind</th><th>from s</th><th>to s</th><th>length s</th>'
                    '<th>extreme force N</th></tr>' + ''.join(rows) + '</table>') if rows else (
        '<p class="ok">None: while sliding the force stayed within h* &plusmn; '
        f'{FORCE_BAND_N:g} N and the tool never left the surface.</p>')
    mode_rows = ''.join(
        f'<tr><td>{tm:.2f}</td><td style="background:{MODE_COLORS.get(m, "#ccc")}">'
        f'{html.escape(m)}</td><td>{html.escape(r)}</td></tr>' for tm, m, r in transitions)
    head = '<tr><th>run</th>' + ''.join(f'<th>{LABELS[c]}</th>' for c in COLUMNS) + '</tr>'
    if metrics is not None:
        body = '<tr><td>this flight</td>' + ''.join(
            f'<td>{_cell(metrics, c)}</td>' for c in COLUMNS) + '</tr>'
        window = metrics.get('window_s')
        win = (f'<p>Window: t = {window[0]:.2f}..{window[1]:.2f} s (the slide after its '
               'first 2 s). Cells: RMSE / STD; x, y, z, qx, qy in cm, fez in N.</p>'
               if window else '')
    else:
        body = (f'<tr><td>this flight</td><td colspan="{len(COLUMNS)}">no steady sliding '
                'window: not evaluated</td></tr>')
        win = ''
    if paper:
        body += '<tr><td><i>paper, proposed (Table II)</i></td>' + ''.join(
            f'<td><i>{_cell(paper, c)}</i></td>' for c in COLUMNS) + '</tr>'
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>Inspection report: {html.escape(scn.name)}</title>
<style>{CSS}</style></head><body>
<h1>Sliding inspection report &mdash; {html.escape(scn.name)}</h1>
<p>Bag <code>{html.escape(os.path.abspath(bag))}</code>; {len(t)} image_moments samples over
{t_end:.1f} s; final mode <b>{html.escape(final)}</b>. Slide: {slide_s:.1f} s, force within
h* = {h_star:g} N &plusmn; {FORCE_BAND_N:g} N for {100 * share:.1f} % of it;
<span class="{'ok' if verdict else 'bad'}">{len(found)} stretch(es) out of band or without
contact</span>.</p>
<div class="grid">{_img(paths['surface'], CAPTION_SURFACE)}
{_img(paths['scene'], CAPTION_SCENE)}</div>
<h2>Contact lost or force outside h* &plusmn; {FORCE_BAND_N:g} N (while sliding)</h2>
{stretch_html}
{_img(paths['force'], 'Contact force against h* and its band; background: the modes')}
<h2>Modes</h2>
{_img(paths['modes'], 'Mode timeline')}
<table><tr><th>t s</th><th>mode</th><th>reason</th></tr>{mode_rows}</table>
<h2>Against the paper</h2>
{win}<table>{head}{body}</table>
<p style="font-size:11px;color:#777">Written by uam-eval --report.</p>
</body></html>
"""
    index = os.path.join(out_dir, 'index.html')
    with open(index, 'w', encoding='utf-8') as f:
        f.write(page)
    return {'index': index, 'pngs': sorted(paths.values()), 'stretches': found,
            'slide_s': slide_s, 'in_band_share': share}
