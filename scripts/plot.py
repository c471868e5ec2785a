#!/usr/bin/python3
"""Figures (PNG) of a gaitflow store: PCA space, DSI synchronisation, action model, gait analysis.

Usage: /usr/bin/python3 scripts/plot.py --store FILE.h5 --out DIR

Run by `gaitflow plot`. Needs Debian's python3-matplotlib, python3-h5py and python3-numpy.
Every figure whose data the store lacks is skipped with a note; the path of every PNG written is
printed. Exits 2 when the store is missing or unreadable, 1 when a figure failed to draw.

Figures (the first group of a kind gets the plain name, further groups `NAME_<key>.png`):
  pca_variance.png        explained variance ratio per PC and cumulative (method.md §4)
  sync_before_after.png   first 4 PCA dims of all cycles before/after DSI sync (method.md §5-§7)
  distance_matrix.png     N x N synchronisation distances, ordered by subject (method.md §6-§7)
  model_mean_sigma.png    action model mean performance +- 1/3 sigma per dimension (method.md §8)
  model_3d.png            mean performance in PC1-3 with direction vectors and stick figures
  subject_models.png      per-subject mean performances against the action model
  analysis_cosines.png    direction cosines per limb and axis of the analysed performances (method.md §9)
  analysis_angles.png     angle between corresponding limbs per pair, deviation from the model
"""
import argparse
import os
import re
import sys
import traceback

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

try:
    import h5py  # noqa: E402
except ImportError:  # pragma: no cover
    sys.exit("plot: h5py is missing (run with Debian's /usr/bin/python3, apt install python3-h5py)")

DPI = 110

# method.md §1: limbs in store order, as (name, parent joint, child joint).
LIMBS = [
    ("hip", 2, 3), ("torso", 1, 4), ("shoulders", 6, 9), ("neck", 4, 5),
    ("left_thigh", 2, 12), ("right_thigh", 3, 14), ("left_leg", 12, 13), ("right_leg", 14, 15),
    ("left_arm", 6, 7), ("right_arm", 9, 10), ("left_forearm", 7, 8), ("right_forearm", 10, 11),
]
LIMB_INDEX = {name: i for i, (name, _, _) in enumerate(LIMBS)}
# Canonical limb lengths (m) for the stick figures.
LIMB_LENGTH = {
    "hip": 0.20, "torso": 0.50, "shoulders": 0.35, "neck": 0.25, "thigh": 0.42, "leg": 0.42,
    "arm": 0.28, "forearm": 0.26,
}
LEFT_COLOR, RIGHT_COLOR, CENTRE_COLOR = "tab:blue", "tab:red", "0.15"
PSI = r"$\tilde{\psi}_{%d}$"  # PCA score of dimension k

plt.rcParams.update({
    "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 10, "legend.fontsize": 8,
    "figure.titlesize": 12, "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.5,
})


def note(msg):
    print("plot: " + msg)


def text(v):
    return v.decode() if isinstance(v, bytes) else str(v)


def attr(obj, name, default=None):
    v = obj.attrs.get(name, default)
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray) and v.shape == ():
        return v[()]
    return v


def safe(key):
    return re.sub(r"[^A-Za-z0-9._+-]", "_", key)


class Out:
    """Writes figures; the first of a kind gets the plain name, later ones a key suffix."""

    def __init__(self, directory):
        self.dir = directory
        self.used = set()
        self.written = []

    def name(self, base, key=None):
        if base not in self.used or key is None:
            self.used.add(base)
            return base + ".png"
        return "%s_%s.png" % (base, safe(key))

    def save(self, fig, base, key=None):
        path = os.path.join(self.dir, self.name(base, key))
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        self.written.append(path)
        print(path)


def phase(F):
    return np.arange(F) / float(F)


def cycle_labels(f):
    """Per /cycles row: ('02_01', subject, index of the cycle within its trial)."""
    if "cycles/trial" not in f:
        return None
    trials = [text(t) for t in f["cycles/trial"][:]]
    subj = f["cycles/subject"][:] if "cycles/subject" in f else [int(t.split("_")[0]) for t in trials]
    within, seen = [], {}
    for t in trials:
        within.append(seen.get(t, 0))
        seen[t] = seen.get(t, 0) + 1
    return [(t, int(s), k) for t, s, k in zip(trials, subj, within)]


def subject_colors(subjects):
    uniq = sorted(set(int(s) for s in subjects))
    cmap = plt.get_cmap("tab20" if len(uniq) > 10 else "tab10")
    return {s: cmap(i % cmap.N) for i, s in enumerate(uniq)}


def preferred_keys(f):
    """Sync and model keys the analyses were made with: drawn first, under the plain names."""
    keys = []
    if "analysis" in f:
        for k in f["analysis"]:
            for name in ("sync", "model"):
                v = attr(f["analysis"][k], name)
                if v:
                    keys.append(str(v))
    return keys


def ordered(f, keys):
    pref = preferred_keys(f)
    return sorted(keys, key=lambda k: (pref.index(k) if k in pref else len(pref), k))


def sync_groups(f, scope):
    if "sync" not in f:
        return []
    keys = [k for k in f["sync"] if attr(f["sync"][k], "scope", "all") == scope]
    return [(k, f["sync"][k]) for k in ordered(f, keys)]


# ----------------------------------------------------------------------------------------------
# 1. PCA variance


def fig_pca_variance(f, out):
    if "pca/explained_variance_ratio" not in f:
        return note("no /pca/explained_variance_ratio: pca_variance.png skipped")
    r = np.asarray(f["pca/explained_variance_ratio"][:], dtype=float)
    n = len(r)
    b_mark = 10
    syncs = sync_groups(f, "all")
    if syncs:
        b_mark = int(attr(syncs[0][1], "b", 10))
    cum = np.cumsum(r)
    ks = np.arange(1, n + 1)
    fig, (ax, axl) = plt.subplots(1, 2, figsize=(12, 4.6), gridspec_kw={"width_ratios": [3, 2]})
    ax.bar(ks, 100 * r, color="tab:blue", alpha=0.8, label="per component")
    ax.plot(ks, 100 * cum, "o-", color="tab:orange", ms=3.5, lw=1.5, label="cumulative")
    if 1 <= b_mark <= n:
        ax.axvline(b_mark + 0.5, color="tab:red", ls="--", lw=1.2,
                   label="b = %d (%.1f%% cumulative)" % (b_mark, 100 * cum[b_mark - 1]))
        ax.annotate("%.1f%%" % (100 * cum[b_mark - 1]), (b_mark, 100 * cum[b_mark - 1]),
                    xytext=(b_mark + 3, 100 * cum[b_mark - 1] - 18), color="tab:red",
                    arrowprops=dict(arrowstyle="->", color="tab:red"))
    for thr in (90, 95, 99):
        k = int(np.searchsorted(100 * cum, thr) + 1)
        if k <= n:
            ax.text(1.6, thr, "%d%% at b=%d" % (thr, k), ha="left", va="bottom", fontsize=7, color="0.35")
            ax.axhline(thr, color="0.6", lw=0.6, ls=":")
    ax.set_xlim(0.3, n + 0.7)
    ax.set_ylim(0, 103)
    ax.set_xlabel("principal component b")
    ax.set_ylabel("explained variance (%)")
    ax.set_xticks(ks[::2] if n > 20 else ks)
    ax.legend(loc="center right")
    ax.set_title("Explained variance of the PCA space Ω (%d dims)" % n)
    pos = np.clip(r, 1e-12, None)
    axl.semilogy(ks, 100 * pos, "o-", ms=3, color="tab:blue")
    if 1 <= b_mark <= n:
        axl.axvline(b_mark + 0.5, color="tab:red", ls="--", lw=1.2)
    axl.set_xlabel("principal component b")
    axl.set_ylabel("explained variance (%, log scale)")
    axl.set_title("Per-component variance, log scale")
    ev = f["pca/eigenvalues"][:] if "pca/eigenvalues" in f else None
    n_post = f["postures/data"].shape[0] if "postures/data" in f else None
    sub = "PCA over %s postures" % (format(n_post, ",") if n_post else "the training")
    if ev is not None:
        sub += "; total variance Σλ = %.3f" % float(np.sum(ev))
    fig.suptitle(sub, y=0.995, fontsize=9, color="0.3")
    fig.tight_layout()
    out.save(fig, "pca_variance")


# ----------------------------------------------------------------------------------------------
# 2. Sync before / after


def fig_sync_before_after(f, out):
    groups = sync_groups(f, "all")
    if not groups:
        return note("no /sync group of scope all: sync_before_after.png skipped")
    labels = cycle_labels(f)
    for key, g in groups:
        if "resampled" not in g or "synchronized" not in g:
            note("/sync/%s lacks resampled/synchronized: skipped" % key)
            continue
        before = g["resampled"][:]
        after = g["synchronized"][:]
        N, F, b = before.shape
        rows = g["cycles"][:] if "cycles" in g else np.arange(N)
        med = int(g["median"][()]) if "median" in g else None
        subj = [labels[int(c)][1] for c in rows] if labels else [0] * N
        colors = subject_colors(subj)
        nd = min(4, b)
        t = phase(F)
        fig, axes = plt.subplots(nd, 2, figsize=(12, 2.5 * nd + 0.9), sharex=True, squeeze=False)
        for d in range(nd):
            lo = min(before[:, :, d].min(), after[:, :, d].min())
            hi = max(before[:, :, d].max(), after[:, :, d].max())
            pad = 0.05 * (hi - lo)
            for c, (data, what) in enumerate(((before, "before"), (after, "after"))):
                ax = axes[d, c]
                for i in range(N):
                    if i != med:
                        ax.plot(t, data[i, :, d], lw=0.6, alpha=0.35, color=colors[subj[i]])
                if med is not None:
                    ax.plot(t, data[med, :, d], lw=2.2, color="black")
                spread = data[:, :, d].std(axis=0).mean()
                ax.set_title("PC%d %s synchronisation (mean across-cycle s.d. %.3f)" % (d + 1, what, spread))
                ax.set_ylim(lo - pad, hi + pad)
                ax.set_xlim(0, 1)
                if c == 0:
                    ax.set_ylabel(PSI % (d + 1) + " (PC score)")
        for ax in axes[-1]:
            ax.set_xlabel("normalised time p/F (gait cycle)")
        from matplotlib.lines import Line2D
        handles = [Line2D([], [], color=colors[s], lw=1.5) for s in sorted(colors)]
        names = ["S%02d" % s for s in sorted(colors)]
        if med is not None:
            handles.insert(0, Line2D([], [], color="black", lw=2.2))
            mt = ("%s cycle %d" % (labels[int(rows[med])][0], labels[int(rows[med])][2])) if labels else "#%d" % med
            names.insert(0, "median (pattern): " + mt)
        fig.legend(handles, names, loc="lower center", ncol=min(len(names), 7), frameon=False)
        fig.suptitle("%d walking cycles in the first %d PCA dimensions, before and after DSI "
                     "synchronisation to the median\n(b=%s, μ=%s, D=%s, F=%d, boundary=%s; colour = subject)"
                     % (N, nd, attr(g, "b"), attr(g, "mu"), attr(g, "D"), F, attr(g, "boundary")))
        fig.tight_layout(rect=(0, 0.07 if len(names) > 7 else 0.045, 1, 1))
        out.save(fig, "sync_before_after", key)


# ----------------------------------------------------------------------------------------------
# 7. Distance matrix


def fig_distance_matrix(f, out):
    groups = [(k, g) for k, g in sync_groups(f, "all") if "distance" in g]
    if not groups:
        return note("no /sync/<key>/distance of scope all: distance_matrix.png skipped")
    labels = cycle_labels(f)
    from matplotlib.colors import LogNorm
    for key, g in groups:
        Dm = np.asarray(g["distance"][:], dtype=float)
        N = Dm.shape[0]
        rows = g["cycles"][:] if "cycles" in g else np.arange(N)
        subj = np.array([labels[int(c)][1] for c in rows]) if labels else np.zeros(N, int)
        order = np.argsort(subj, kind="stable")
        M = Dm[np.ix_(order, order)].copy()
        s = subj[order]
        off = ~np.eye(N, dtype=bool)
        pos = M[off & (M > 0)]
        fig, ax = plt.subplots(figsize=(9.2, 8))
        Mm = np.ma.masked_where(~off | (M <= 0), M)
        cmap = plt.get_cmap("viridis").copy()
        cmap.set_bad("white")
        norm = LogNorm(vmin=max(pos.min(), 1e-9), vmax=pos.max()) if pos.size else None
        im = ax.imshow(Mm, cmap=cmap, norm=norm, interpolation="nearest")
        bounds = np.flatnonzero(np.diff(s)) + 0.5
        for x in bounds:
            ax.axhline(x, color="white", lw=0.8)
            ax.axvline(x, color="white", lw=0.8)
        edges = np.concatenate([[-0.5], bounds, [N - 0.5]])
        centres = 0.5 * (edges[:-1] + edges[1:])
        names = ["S%02d" % v for v in s[np.concatenate([[0], (bounds + 0.5).astype(int)])]]
        ax.set_xticks(centres)
        ax.set_xticklabels(names, rotation=90)
        ax.set_yticks(centres)
        ax.set_yticklabels(names)
        ax.grid(False)
        if "median" in g:
            med = int(g["median"][()])
            mpos = int(np.flatnonzero(order == med)[0])
            ax.plot([mpos], [mpos], marker="*", ms=14, color="red", mec="white", ls="none",
                    label="median (pattern) cycle")
            ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
        ax.set_xlabel("cycle m (synchronised onto n), grouped by subject")
        ax.set_ylabel("base cycle n, grouped by subject")
        cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
        cb.set_label("synchronisation distance D(n,m) = S(F−1,0)  (log scale, PC units²)")
        # Within- vs between-subject summary.
        same = (s[:, None] == s[None, :]) & off
        w = np.median(M[same]) if same.any() else float("nan")
        bt = np.median(M[~same & off]) if (~same & off).any() else float("nan")
        ax.set_title("DSI distance matrix, %d cycles (b=%s, μ=%s, D=%s)\nmedian within-subject %.1f, "
                     "between-subject %.1f" % (N, attr(g, "b"), attr(g, "mu"), attr(g, "D"), w, bt))
        fig.tight_layout()
        out.save(fig, "distance_matrix", key)


# ----------------------------------------------------------------------------------------------
# 3. Model mean +- sigma


def action_models(f):
    if "models" not in f:
        return []
    keys = [k for k in f["models"] if "all" in f["models"][k] and "mean" in f["models"][k]["all"]]
    return [(k, f["models"][k]["all"]) for k in ordered(f, keys)]


def fig_model_mean_sigma(f, out):
    models = action_models(f)
    if not models:
        return note("no /models/<key>/all: model_mean_sigma.png skipped")
    for key, m in models:
        mean = m["mean"][:]
        sigma = m["sigma"][:] if "sigma" in m else np.zeros_like(mean)
        F, b = mean.shape
        t = phase(F)
        ncol = 2 if b <= 8 else (3 if b <= 12 else 4)
        nrow = int(np.ceil(b / ncol))
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 2.2 * nrow + 0.8), sharex=True,
                                 squeeze=False)
        for d in range(nrow * ncol):
            ax = axes.flat[d]
            if d >= b:
                ax.set_visible(False)
                continue
            mu, sd = mean[:, d], sigma[:, d]
            ax.fill_between(t, mu - 3 * sd, mu + 3 * sd, color="tab:blue", alpha=0.18, lw=0, label="±3σ")
            ax.fill_between(t, mu - sd, mu + sd, color="tab:blue", alpha=0.35, lw=0, label="±1σ")
            ax.plot(t, mu, color="navy", lw=1.6, label=r"mean $\bar{\Psi}$")
            ax.set_xlim(0, 1)
            ax.set_title("PC%d (mean σ = %.3f)" % (d + 1, sd.mean()))
            ax.set_ylabel(PSI % (d + 1))
            if d == 0:
                ax.legend(loc="best", ncol=3, fontsize=7)
        for ax in axes[-1]:
            ax.set_xlabel("phase p/F")
        for c in range(ncol):
            if (nrow - 1) * ncol + c >= b:
                axes[nrow - 2, c].set_xlabel("phase p/F")
                axes[nrow - 2, c].tick_params(labelbottom=True)
        fig.suptitle(r"Action model $\Gamma$ (all subjects): mean performance $\bar{\Psi}_t$ $\pm$ $\sigma_t$ (1 and 3) per PCA dimension" "\n"
                     "%s cycles, model %s" % (attr(m, "n_cycles", "?"), key))
        fig.tight_layout()
        out.save(fig, "model_mean_sigma", key)


# ----------------------------------------------------------------------------------------------
# 4. Model in 3D with stick figures


def reconstruct(f, scores):
    """Direction cosines (12 x 3, each row unit) from PCA scores (length <= 36)."""
    mean = f["pca/mean"][:]
    comps = f["pca/components"][:]
    k = min(len(scores), comps.shape[0])
    psi = mean + scores[:k] @ comps[:k]
    u = psi.reshape(12, 3)
    n = np.linalg.norm(u, axis=1, keepdims=True)
    return u / np.where(n > 0, n, 1)


def skeleton(u):
    """Joint positions (dict joint -> xyz) from 12 unit limb directions (heading frame)."""
    L = LIMB_LENGTH
    dirs = {name: u[i] for i, (name, _, _) in enumerate(LIMBS)}
    J = {1: np.zeros(3)}
    J[2] = J[1] - dirs["hip"] * L["hip"] / 2
    J[3] = J[1] + dirs["hip"] * L["hip"] / 2
    J[4] = J[1] + dirs["torso"] * L["torso"]
    J[6] = J[4] - dirs["shoulders"] * L["shoulders"] / 2
    J[9] = J[4] + dirs["shoulders"] * L["shoulders"] / 2
    J[5] = J[4] + dirs["neck"] * L["neck"]
    J[12] = J[2] + dirs["left_thigh"] * L["thigh"]
    J[14] = J[3] + dirs["right_thigh"] * L["thigh"]
    J[13] = J[12] + dirs["left_leg"] * L["leg"]
    J[15] = J[14] + dirs["right_leg"] * L["leg"]
    J[7] = J[6] + dirs["left_arm"] * L["arm"]
    J[10] = J[9] + dirs["right_arm"] * L["arm"]
    J[8] = J[7] + dirs["left_forearm"] * L["forearm"]
    J[11] = J[10] + dirs["right_forearm"] * L["forearm"]
    return J


def limb_color(name):
    return LEFT_COLOR if name.startswith("left") else RIGHT_COLOR if name.startswith("right") else CENTRE_COLOR


def draw_stick(ax, J, title=None):
    """Sagittal view: heading frame x (forward) right, z (up) up; right side drawn on top."""
    order = sorted(LIMBS, key=lambda l: (1 if l[0].startswith("right") else 0))
    for name, a, c in order:
        ax.plot([J[a][0], J[c][0]], [J[a][2], J[c][2]], color=limb_color(name), lw=2.2,
                solid_capstyle="round", zorder=3 if name.startswith("right") else 2)
    ax.plot([J[5][0]], [J[5][2]], "o", ms=7, color=CENTRE_COLOR, zorder=4)
    ground = min(J[13][2], J[15][2])
    ax.axhline(ground, color="0.6", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlim(-0.6, 0.6)
    ax.set_ylim(-0.95, 1.0)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)
    if title:
        ax.set_title(title, fontsize=8)


def fig_model_3d(f, out):
    models = action_models(f)
    if not models:
        return note("no /models/<key>/all: model_3d.png skipped")
    if "pca/mean" not in f or "pca/components" not in f:
        return note("no /pca/mean or /pca/components: model_3d.png skipped")
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401
    from matplotlib.lines import Line2D
    for key, m in models:
        mean = m["mean"][:]
        F, b = mean.shape
        if b < 3:
            note("model %s has b=%d < 3: model_3d.png skipped" % (key, b))
            continue
        direc = m["direction"][:] if "direction" in m else None
        nfig = 6
        samples = [int(round(i * F / nfig)) % F for i in range(nfig)]
        fig = plt.figure(figsize=(12, 10.5))
        gs = fig.add_gridspec(2, nfig, height_ratios=[2.1, 1.25], hspace=0.06, wspace=0.04)
        ax = fig.add_subplot(gs[0, :], projection="3d")
        c = np.vstack([mean[:, :3], mean[:1, :3]])  # closed (periodic) curve
        t = phase(F + 1)
        cmap = plt.get_cmap("twilight_shifted")
        for i in range(F):
            ax.plot(c[i:i + 2, 0], c[i:i + 2, 1], c[i:i + 2, 2], color=cmap(t[i]), lw=2.4)
        if direc is not None:
            step = max(1, F // 28)
            idx = np.arange(0, F, step)
            span = np.ptp(mean[:, :3], axis=0).max()
            v = direc[idx, :3]
            ax.quiver(mean[idx, 0], mean[idx, 1], mean[idx, 2], v[:, 0], v[:, 1], v[:, 2],
                      length=0.07 * span, normalize=False, color="0.25", lw=0.9,
                      arrow_length_ratio=0.35)
        for n, s in enumerate(samples):
            ax.scatter([mean[s, 0]], [mean[s, 1]], [mean[s, 2]], s=70, color="gold", edgecolor="black",
                       depthshade=False, zorder=5)
            ax.text(mean[s, 0], mean[s, 1], mean[s, 2], "  %d" % (n + 1), fontsize=11, weight="bold")
        ax.set_xlabel(PSI % 1 + " (PC1)")
        ax.set_ylabel(PSI % 2 + " (PC2)")
        ax.set_zlabel(PSI % 3 + " (PC3)")
        ax.view_init(elev=24, azim=-58)
        sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 1))
        cb = fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.06)
        cb.set_label("phase p/F")
        handles = [Line2D([], [], color="0.25", lw=1, marker=">", ms=5, label=r"direction $\bar{v}_t$ (its PC1-3 part)"),
                   Line2D([], [], color="gold", marker="o", mec="black", ls="none", ms=8,
                          label="sampled postures 1-%d (below)" % nfig)]
        ax.legend(handles=handles, loc="upper left", fontsize=8)
        ax.set_title(r"Action model: mean performance $\bar{\Psi}$ in the first 3 PCA dimensions (%s cycles)"
                     % attr(m, "n_cycles", "?"))
        for n, s in enumerate(samples):
            a2 = fig.add_subplot(gs[1, n])
            draw_stick(a2, skeleton(reconstruct(f, mean[s])), "%d: phase %.2f" % (n + 1, s / F))
        fig.text(0.5, 0.035, r"Postures reconstructed from all b=%d dims of $\bar{\Psi}_t$ ($\psi = \bar{\psi} + \sum_k \tilde{\psi}_k e_k$), "
                 "sagittal view (heading frame: forward → right, up ↑); left limbs blue, right limbs red, "
                 "canonical limb lengths" % b, ha="center", fontsize=8, color="0.3")
        fig.subplots_adjust(left=0.02, right=0.98, top=0.96, bottom=0.06)
        out.save(fig, "model_3d", key)


# ----------------------------------------------------------------------------------------------
# Per-subject models


def fig_subject_models(f, out):
    if "models" not in f:
        return note("no /models: subject_models.png skipped")
    keys = [k for k in f["models"] if any(n != "all" for n in f["models"][k])]
    if not keys:
        return note("no per-subject models: subject_models.png skipped")
    allm = action_models(f)
    for key in keys:
        g = f["models"][key]
        subs = sorted(n for n in g if n != "all" and "mean" in g[n])
        if not subs:
            continue
        F, b = g[subs[0]]["mean"].shape
        ref = None
        for k, m in allm:
            if k == key or attr(m, "sync", "").replace("_all", "") == attr(g[subs[0]], "sync", "").replace("_subject", ""):
                ref = m["mean"][:]
                break
        if ref is None and allm:
            ref = allm[0][1]["mean"][:]
        nd = min(4, b)
        colors = subject_colors([int(s) for s in subs])
        t = phase(F)
        fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
        for d, ax in enumerate(axes.flat):
            if d >= nd:
                ax.set_visible(False)
                continue
            for s in subs:
                ax.plot(t, g[s]["mean"][:, d], lw=1.2, color=colors[int(s)],
                        label="S%s (%s cycles)" % (s, attr(g[s], "n_cycles", "?")))
            if ref is not None and ref.shape == (F, b):
                ax.plot(t, ref[:, d], lw=2.6, color="black", ls="--", label="action model (all)")
            ax.set_title("PC%d" % (d + 1))
            ax.set_ylabel(PSI % (d + 1))
            ax.set_xlim(0, 1)
        for ax in axes[-1]:
            ax.set_xlabel("phase p/F")
        h, lab = axes.flat[0].get_legend_handles_labels()
        fig.legend(h, lab, loc="center right", frameon=False)
        fig.suptitle("Per-subject mean performances (each synchronised to its own median) vs the action model\n"
                     "model %s" % key)
        fig.tight_layout(rect=(0, 0, 0.83, 1))
        out.save(fig, "subject_models", key)


# ----------------------------------------------------------------------------------------------
# 5./6. Analysis


def analysis_groups(f):
    if "analysis" not in f:
        return []
    return [(k, f["analysis"][k]) for k in f["analysis"]]


def perf_labels(g, f, P):
    spec = attr(g, "cycles_spec", "")
    labs = [s.strip() for s in str(spec).split(",") if s.strip()]
    if len(labs) == P:
        return labs
    labels = cycle_labels(f)
    if "cycles" in g and labels:
        return ["%s:%d" % (labels[int(c)][0], labels[int(c)][2]) for c in g["cycles"][:]]
    return ["performance %d" % (i + 1) for i in range(P)]


def limb_names(g, L):
    names = [s.strip() for s in str(attr(g, "limbs", "")).split(",") if s.strip()]
    return names if len(names) == L else ["limb %d" % (i + 1) for i in range(L)]


def axis_names(g):
    frame = str(attr(g, "frame", "world"))
    if frame == "heading":
        return ["x (forward)", "y (left)", "z (up)"], "heading frame"
    return ["x", "y (up)", "z"], "CMU world axes"


def fig_analysis_cosines(f, out):
    groups = [(k, g) for k, g in analysis_groups(f) if "cosines" in g]
    if not groups:
        return note("no /analysis/<key>/cosines: analysis_cosines.png skipped")
    for key, g in groups:
        cos = g["cosines"][:]
        P, L, F, _ = cos.shape
        perfs = perf_labels(g, f, P)
        limbs = limb_names(g, L)
        axn, frame = axis_names(g)
        t = phase(F)
        colors = plt.get_cmap("tab10")
        fig, axes = plt.subplots(L, 3, figsize=(12, 2.2 * L + 1.2), sharex=True, squeeze=False)
        for li in range(L):
            for c in range(3):
                ax = axes[li, c]
                for p in range(P):
                    ax.plot(t, cos[p, li, :, c], lw=1.5, color=colors(p % 10), label=perfs[p])
                lo, hi = cos[:, li, :, c].min(), cos[:, li, :, c].max()
                span = max(hi - lo, 0.1) * 1.16  # flat curves are not blown up into noise
                mid = 0.5 * (hi + lo)
                lo, hi = mid - span / 2, mid + span / 2
                if lo < -1.005:  # a cosine lies in [-1, 1]: slide the window inside
                    lo, hi = -1.005, hi + (-1.005 - lo)
                if hi > 1.005:
                    lo, hi = lo - (hi - 1.005), 1.005
                ax.set_ylim(lo, hi)
                ax.set_xlim(0, 1)
                if li == 0:
                    ax.set_title("component %s" % axn[c])
                if c == 0:
                    ax.set_ylabel("%s\ndirection cosine" % limbs[li].replace("_", " "))
        for ax in axes[-1]:
            ax.set_xlabel("phase p/F (synchronised)")
        h, lab = axes[0, 0].get_legend_handles_labels()
        fig.legend(h, lab, loc="lower center", ncol=P, frameon=False)
        fig.suptitle("Gait analysis: limb direction cosines (%s) of %d synchronised performances\n"
                     "model %s" % (frame, P, attr(g, "model", key)))
        fig.tight_layout(rect=(0, 0.035, 1, 1))
        out.save(fig, "analysis_cosines", key)


def fig_analysis_angles(f, out):
    groups = [(k, g) for k, g in analysis_groups(f) if "angles" in g or "deviation_norm" in g]
    if not groups:
        return note("no /analysis/<key>/angles: analysis_angles.png skipped")
    for key, g in groups:
        ang = g["angles"][:] if "angles" in g else None
        dev = g["deviation_norm"][:] if "deviation_norm" in g else None
        P = dev.shape[0] if dev is not None else int(np.max(g["pairs"][:]) + 1)
        perfs = perf_labels(g, f, P)
        L = ang.shape[1] if ang is not None else 0
        limbs = limb_names(g, L)
        pairs = g["pairs"][:] if "pairs" in g else None
        ncol = 2 if L > 1 else 1
        arow = int(np.ceil(L / ncol))
        nrow = arow + (1 if dev is not None else 0)
        fig = plt.figure(figsize=(12, 2.8 * nrow + 1.0))
        gs = fig.add_gridspec(nrow, ncol)
        colors = plt.get_cmap("Dark2")
        pcol = plt.get_cmap("tab10")
        for li in range(L):
            ax = fig.add_subplot(gs[li // ncol, li % ncol])
            F = ang.shape[2]
            t = phase(F)
            for q in range(ang.shape[0]):
                lab = ("%s vs %s" % (perfs[pairs[q][0]], perfs[pairs[q][1]])) if pairs is not None else "pair %d" % q
                ax.plot(t, ang[q, li], lw=1.5, color=colors(q % 8), label=lab)
            ax.set_title("%s: angle between corresponding limbs" % limbs[li].replace("_", " "))
            ax.set_ylabel("angle (degrees)")
            ax.set_xlabel("phase p/F")
            ax.set_xlim(0, 1)
            ax.set_ylim(bottom=0)
            if li == 0:
                ax.legend(loc="upper left", fontsize=7)
        if dev is not None:
            ax = fig.add_subplot(gs[arow, :])
            F = dev.shape[1]
            t = phase(F)
            for p in range(P):
                ax.plot(t, dev[p], lw=1.5, color=pcol(p % 10), label="%s (mean %.2f)" % (perfs[p], dev[p].mean()))
            b = g["deviation"].shape[2] if "deviation" in g else None
            if b:
                ax.axhline(np.sqrt(b), color="0.4", ls="--", lw=1, label="√b = %.2f (typical cycle)" % np.sqrt(b))
            ax.set_title(r"deviation from the action model $\|(\tilde{\psi}_t - \bar{\Psi}_t)/\sigma_t\|$ over %s dims" % (b or "b"))
            ax.set_ylabel("deviation (σ units)")
            ax.set_xlabel("phase p/F")
            ax.set_xlim(0, 1)
            ax.set_ylim(bottom=0)
            ax.legend(loc="upper left", fontsize=7)
        fig.suptitle("Gait analysis: differences between synchronised performances\nmodel %s"
                     % attr(g, "model", key))
        fig.tight_layout()
        out.save(fig, "analysis_angles", key)


# ----------------------------------------------------------------------------------------------


FIGURES = [fig_pca_variance, fig_sync_before_after, fig_distance_matrix, fig_model_mean_sigma,
           fig_model_3d, fig_subject_models, fig_analysis_cosines, fig_analysis_angles]


def store_parser(description):
    """The command line of plot.py and report.py: --store, then what the caller adds."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--store", required=True, help="HDF5 store written by gaitflow")
    return ap


def no_store(prog, store):
    """True, after saying so on stderr, when `store` is not a file (the caller exits with 2)."""
    if os.path.isfile(store):
        return False
    print("%s: %s: no such store" % (prog, store), file=sys.stderr)
    return True


def make_dir(prog, path):
    """Creates `path` (and its parents); False, after saying why on stderr, when it cannot."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        print("%s: cannot create %s: %s" % (prog, path, e), file=sys.stderr)
        return False
    return True


def main(argv=None):
    ap = store_parser("Draw the figures (PNG) of a gaitflow store.")
    ap.add_argument("--out", default="figures", help="output directory (created)")
    args = ap.parse_args(argv)
    if no_store("plot", args.store):
        return 2
    try:
        f = h5py.File(args.store, "r")
    except Exception as e:  # not HDF5, permissions, truncated...
        print("plot: %s: cannot read the store as HDF5 (%s)" % (args.store, e), file=sys.stderr)
        return 2
    if not make_dir("plot", args.out):
        f.close()
        return 2
    out = Out(args.out)
    failed = []
    with f:
        for fn in FIGURES:
            try:
                fn(f, out)
            except Exception:
                plt.close("all")
                failed.append(fn.__name__)
                print("plot: %s failed:\n%s" % (fn.__name__, traceback.format_exc()), file=sys.stderr)
    if failed:
        print("plot: %d figure(s) failed: %s" % (len(failed), ", ".join(failed)), file=sys.stderr)
        return 1
    if not out.written:
        note("the store holds nothing to plot")
    return 0


if __name__ == "__main__":
    sys.exit(main())
