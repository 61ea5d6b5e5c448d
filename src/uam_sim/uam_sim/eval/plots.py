"""Figures like the paper's Figs 4-9 and 17-19 (matplotlib, Agg backend, PNG files).

Input is a dict of arrays (``RunLog.arrays()`` or the bag reader's equivalent):
``t_s``, ``mode``, ``corners_px`` (N, 4, 2), ``tool_w`` (N, 3), ``p_cam_w``, ``q_meas``,
``q_star``, ``h_true`` (N, 3) or ``h_z`` (N,), ``d_hat_w`` and optionally ``d_true_w``.
"""

import os
from typing import Dict, List, Mapping, Optional

import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from uam_common.modes import Mode  # noqa: E402


def _h_z(a: Mapping[str, np.ndarray]) -> np.ndarray:
    return a['h_z'] if 'h_z' in a else a['h_true'][:, 2]


def _shade_sliding(ax, a: Mapping[str, np.ndarray]) -> None:
    sl = np.asarray(a['mode']) == Mode.SLIDING
    if sl.any():
        t = a['t_s'][sl]
        ax.axvspan(t[0], t[-1], color='0.9', zorder=0, label='SLIDING')


def write_plots(a: Mapping[str, np.ndarray], out_dir: str, h_star_z: float,
                vs: Optional[Mapping[str, np.ndarray]] = None,
                labels=('run', 'vs')) -> List[str]:
    """Write the PNG figures into ``out_dir`` and return their paths.

    With ``vs`` (a second run) the force, moment and position figures overlay both,
    like the paper's Figs 17-19.
    """
    os.makedirs(out_dir, exist_ok=True)
    runs = [(labels[0], a)] + ([(labels[1], vs)] if vs is not None else [])
    paths = []

    def save(fig, name):
        p = os.path.join(out_dir, name)
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    c = a.get('corners_px')
    if c is not None and len(c) and np.isfinite(c).any():
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        for i in range(4):
            ax.plot(c[:, i, 0], c[:, i, 1], lw=0.8, label=f'corner {i + 1}')
        ax.set_xlim(0, 640)
        ax.set_ylim(480, 0)
        ax.set_xlabel('u [px]')
        ax.set_ylabel('v [px]')
        ax.set_title('Pixel trajectories of the tag corners')
        ax.legend(fontsize=7)
        save(fig, 'corners_px.png')

    fig = plt.figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot(projection='3d')
    for lab, r in runs:
        tw = r.get('tool_w')
        if tw is not None and len(tw):
            ax.plot(tw[:, 0], tw[:, 1], tw[:, 2], lw=0.8, label=lab)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.set_title('End-effector path (W)')
    ax.legend(fontsize=7)
    save(fig, 'path_3d.png')

    fig, ax = plt.subplots(figsize=(7, 3.5))
    _shade_sliding(ax, a)
    for lab, r in runs:
        ax.plot(r['t_s'], _h_z(r), lw=0.8, label=f'h_z {lab}')
    ax.axhline(h_star_z, color='k', ls='--', lw=0.8, label='h*_z')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('contact force [N]')
    ax.legend(fontsize=7)
    save(fig, 'contact_force.png')

    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, name in enumerate('xyz'):
        _shade_sliding(axes[i], a)
        for lab, r in runs:
            axes[i].plot(r['t_s'], r['p_cam_w'][:, i], lw=0.8, label=lab)
        axes[i].set_ylabel(f'{name} [m]')
    axes[-1].set_xlabel('t [s]')
    axes[0].legend(fontsize=7)
    axes[0].set_title('Camera position (W)')
    save(fig, 'positions.png')

    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, name in enumerate(('q_x', 'q_y', 'q_z')):
        _shade_sliding(axes[i], a)
        for lab, r in runs:
            axes[i].plot(r['t_s'], r['q_meas'][:, i], lw=0.8, label=f'{name} {lab}')
        axes[i].plot(a['t_s'], a['q_star'][:, i], 'k--', lw=0.8, label=f'{name}*')
        axes[i].set_ylabel(f'{name} [m]')
        axes[i].legend(fontsize=7)
    axes[-1].set_xlabel('t [s]')
    axes[0].set_title('Image moments and references')
    save(fig, 'moments.png')

    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, name in enumerate('xyz'):
        for lab, r in runs:
            axes[i].plot(r['t_s'], r['d_hat_w'][:, i], lw=0.8, label=f'd_hat {lab}')
            if 'd_true_w' in r:
                axes[i].plot(r['t_s'], r['d_true_w'][:, i], lw=0.6, alpha=0.6,
                             label=f'd {lab}')
        axes[i].set_ylabel(f'd_{name} [N]')
        axes[i].legend(fontsize=7)
    axes[-1].set_xlabel('t [s]')
    axes[0].set_title('Disturbance and its estimate (W)')
    save(fig, 'observer.png')
    return paths


def arrays_from_log(log) -> Dict[str, np.ndarray]:
    """Return the plotting arrays of a headless ``RunLog``."""
    return log.arrays()
