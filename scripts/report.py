#!/usr/bin/python3
"""One self-contained static HTML report of a gaitflow store.

Usage: /usr/bin/python3 scripts/report.py --store FILE.h5 --out DIR [--link] [--jobs N] [--quiet]
                                          [--format png|svg] [--dpi N]

Run by `gaitflow report` (and `gaitflow paper`). Needs Debian's python3-matplotlib, python3-h5py
and python3-numpy. Writes
  DIR/report.html     the page: every figure embedded as a base64 PNG or SVG (no network, no other
                      file needed; `--link` refers to DIR/figures/ instead of embedding them)
  DIR/figures/        the figures: scripts/plot.py's list (FIGURES), the same set `gaitflow plot`
                      draws, and figures.json (each file's title, caption and store key)
Sections: data set (trials, cycles per subject, discards and why), PCA space, synchronisation
before/after, the action model (mean ± 3σ, direction vectors, stick-figure postures), gait
analysis, gait identification (a confusion heatmap per /identify/<key> run) and parameter sweeps
(/sweeps/<key>: a table and accuracy against each swept parameter). What the store lacks is
named in its section with the command that makes it.

The page carries a small inline script that, on load, checks that every image decoded
(naturalWidth > 0) and records the result on <body> (data-checked, data-images,
data-broken-images, data-js-errors), so a headless browser can verify the page.

Exit status: 0; 2 when the store is missing or unreadable; 1 when a figure failed (the page is
still written, with the failure shown in its section).
"""
import time

T_SCRIPT = time.monotonic()  # before the imports (matplotlib's is most of the start)
import base64  # noqa: E402
import datetime  # noqa: E402
import html  # noqa: E402
import multiprocessing  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import traceback  # noqa: E402

sys.dont_write_bytecode = True  # no __pycache__ beside the scripts (source tree or install prefix)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import plot  # noqa: E402  (sets the Agg backend and the figures' style)
from plot import (RESULT_COLUMNS, attr, np, num, pct, plt, scalar, short_reason,  # noqa: E402
                  sweep_columns, sweep_members, swept, text)

try:
    import h5py  # noqa: E402
except ImportError:  # pragma: no cover
    sys.exit("report: h5py is missing (run with Debian's /usr/bin/python3, apt install python3-h5py)")

def esc(v):
    return html.escape(str(v), quote=True)


class Clock:
    """CPU seconds a drawing task spends reading the store (h5py calls): the split `gaitflow
    paper` prints (with savefig's, plot.Out.save_seconds). The h5py entry points are wrapped once
    per process."""
    reads = 0.0
    depth = 0

    @classmethod
    def wrap_h5py(cls):
        if getattr(h5py, "_gaitflow_timed", False):
            return
        def timed(fn):
            def run(*a, **k):
                if cls.depth:
                    return fn(*a, **k)
                cls.depth += 1
                t = time.process_time()
                try:
                    return fn(*a, **k)
                finally:
                    cls.reads += time.process_time() - t
                    cls.depth -= 1
            return run
        for klass, names in ((h5py.Dataset, ("__getitem__", "__len__")),
                             (h5py.Group, ("__getitem__", "__contains__", "__iter__", "__len__")),
                             (h5py.AttributeManager, ("__getitem__", "__contains__", "__iter__"))):
            for n in names:
                setattr(klass, n, timed(getattr(klass, n)))
        h5py._gaitflow_timed = True


def draw_task(task):
    """Runs one figure function (in a worker process): returns its records, notes, failure and
    the seconds it took (all, reading the store, savefig)."""
    store, figdir, fn_name, key, fmt, dpi = task
    Clock.wrap_h5py()
    t0, r0 = time.process_time(), Clock.reads
    notes = []
    plot.note = notes.append  # plot.py's functions report what they skip through note()
    out = plot.Out(figdir, fmt, dpi, quiet=True)
    error = None
    try:
        with h5py.File(store, "r") as f:
            plot.draw(plot.FIGURE_BY_NAME[fn_name], f, out, key)
    except Exception:
        plot.forget_kept()
        plt.close("all")
        error = traceback.format_exc()
    return {"fn": fn_name, "key": key, "records": out.records, "shown": out.shown, "manifest": out.manifest,
            "notes": notes, "error": error, "seconds": time.process_time() - t0, "reads": Clock.reads - r0,
            "savefig": out.save_seconds}


class Drawer:
    """Draws tasks in `jobs` forked processes (jobs <= 1: here, at once), in the order given;
    results() waits for them all and returns them in figure order (plot.FIGURES, then key order
    as listed), whatever order they were drawn in. Fork: the workers inherit the imported
    modules; no HDF5 file is open in the parent when they start."""

    def __init__(self, jobs):
        self.pool = multiprocessing.get_context("fork").Pool(jobs) if jobs > 1 else None
        self.pending = []  # (order, AsyncResult or result)

    def submit(self, tasks):
        for order, task in tasks:
            self.pending.append((order, self.pool.apply_async(draw_task, (task,)) if self.pool else draw_task(task)))

    def results(self):
        out = [(o, r.get() if self.pool else r) for o, r in self.pending]
        if self.pool:
            self.pool.close()
            self.pool.join()
        return [r for _, r in sorted(out, key=lambda x: x[0])]

    def abort(self):
        if self.pool:
            self.pool.terminate()
            self.pool.join()


def figure_tasks(f, store, figdir, fmt, dpi, sections=None, keyed=None):
    """(order, task) per figure to draw, of the kinds in `sections` (None: all) and, where `keyed`
    is True or False, only the kinds drawn key by key or only the others: one task per figure
    kind, or per key for the kinds drawn key by key; the costliest first, so that the workers end
    together. Cost in units of about 70 ms of CPU (measured on the paper store, docs/performance.md):
    a segmentation figure 1 + a quarter per trial (one panel, a band per trial), a gait-events
    figure 3, a confusion heatmap 2, a sweep 5, any other figure (several panels) 5."""
    tasks = []
    for i, fg in enumerate(plot.FIGURES):
        if (sections is not None and fg.section not in sections) or (keyed is not None and bool(fg.keys) != keyed):
            continue
        for j, k in enumerate((fg.keys(f) if fg.keys else None) or [None]):
            tasks.append(((i, j), (store, figdir, fg.name, k, fmt, dpi)))
    trials = {}
    if "trials" in f:
        for x in f["trials"]:
            sub = "%02d" % int(attr(f["trials"][x], "subject", 0))
            trials[sub] = trials.get(sub, 0) + 1

    def cost(t):
        fn, key = t[1][2], t[1][3]
        if fn == "fig_segmentation":
            return 1 + trials.get(key, 1) / 4
        return {"fig_gait_events": 3, "fig_confusion": 2, "fig_sweep": 5}.get(fn, 5)
    return sorted(tasks, key=lambda t: -cost(t))


# ----------------------------------------------------------------------------------------------
# Reading the store


def read_dataset(f):
    d = {"trials": [], "subjects": {}, "discarded": [], "cycles": 0, "postures": 0}
    if "trials" in f:
        for t in f["trials"]:
            g = f["trials"][t]
            d["trials"].append({
                "id": t, "subject": int(attr(g, "subject", 0)), "format": attr(g, "format", "?"),
                "frames": int(attr(g, "frames", 0)), "fps": float(attr(g, "fps", 120.0)),
                "kept": 0, "discarded": []})
    by_id = {t["id"]: t for t in d["trials"]}
    if "cycles/subject" in f:
        subj = f["cycles/subject"][:]
        trial = [text(t) for t in f["cycles/trial"][:]]
        start, stop = f["cycles/start"][:], f["cycles/stop"][:]
        d["cycles"] = len(subj)
        for s, t, a, b in zip(subj, trial, start, stop):
            r = d["subjects"].setdefault(int(s), {"trials": 0, "kept": 0, "frames": 0, "discarded": {}})
            r["kept"] += 1
            r["frames"] += int(b - a)
            if t in by_id:
                by_id[t]["kept"] += 1
        if "cycles/discarded/trial" in f:
            for t, a, b, why in zip(f["cycles/discarded/trial"][:], f["cycles/discarded/start"][:],
                                    f["cycles/discarded/stop"][:], f["cycles/discarded/reason"][:]):
                t, why = text(t), text(why)
                s = by_id[t]["subject"] if t in by_id else int(t.split("_")[0])
                d["discarded"].append((t, int(a), int(b), why))
                r = d["subjects"].setdefault(s, {"trials": 0, "kept": 0, "frames": 0, "discarded": {}})
                r["discarded"][short_reason(why)] = r["discarded"].get(short_reason(why), 0) + 1
                if t in by_id:
                    by_id[t]["discarded"].append(short_reason(why))
    for t in d["trials"]:
        d["subjects"].setdefault(t["subject"], {"trials": 0, "kept": 0, "frames": 0, "discarded": {}})["trials"] += 1
    if "postures/data" in f:
        d["postures"] = f["postures/data"].shape[0]
        d["frame"] = attr(f["postures"], "frame", "?")
    fps = sorted({t["fps"] for t in d["trials"]})
    d["fps"] = fps[0] if len(fps) == 1 else None
    return d


def store_reads(f):
    """(read_dataset, read_gait, read_identify) of the store file f, read once per file (plot.memo):
    report.py's parent reads them while its drawing processes draw the last figures, so the page
    after the last figure only formats and embeds (docs/performance.md)."""
    return tuple(plot.memo(f, "report:" + fn.__name__, lambda fn=fn: fn(f)) for fn in (read_dataset, read_gait, read_identify))


def read_identify(f):
    runs = []
    if "identify" not in f:
        return runs
    for k in f["identify"]:
        g = f["identify"][k]
        if "confusion" not in g:
            continue
        r = {a: attr(g, a) for a in g.attrs}
        r["key"] = k
        r["accuracy"] = scalar(g["accuracy"]) if "accuracy" in g else float("nan")
        r["mean_class_accuracy"] = scalar(g["mean_class_accuracy"]) if "mean_class_accuracy" in g else float("nan")
        # --fusion (issue 17 item 3c): one decision per query trial (or per cycle from its windows).
        r["trial_accuracy"] = scalar(g["trial_accuracy"]) if "trial_accuracy" in g else None
        r["trial_mean_class_accuracy"] = (scalar(g["trial_mean_class_accuracy"])
                                          if "trial_mean_class_accuracy" in g else None)
        r["trials"] = g["trial_true"].shape[0] if "trial_true" in g else None
        r["tests"] = g["true"].shape[0] if "true" in g else (int(g.attrs["n_tests"]) if "n_tests" in g.attrs else None)
        r["subjects"] = len(g["subjects"]) if "subjects" in g else None
        # Honest protocols (issue 17): gallery subjects never tested, and why.
        r["not_testable"] = ["%02d (%s)" % (int(s), text(w)) for s, w in
                             zip(g["not_testable"][()], g["not_testable_reason"][()])] if "not_testable" in g else []
        runs.append(r)

    def fnum(r, k, default=float("nan")):
        try:
            return float(r.get(k, default))
        except (TypeError, ValueError):
            return default

    def is_default(r):
        """The CLI's defaults: covariance pca, alpha 1, d 10, b 10, mu 0.05, D 40, cyclic, global, cycle."""
        return (str(r.get("covariance")) == "pca" and fnum(r, "alpha") == 1.0 and fnum(r, "d", 10) == 10
                and fnum(r, "b", 10) == 10 and fnum(r, "mu", 0.05) == 0.05 and fnum(r, "D", 40) == 40
                and str(r.get("boundary", "cyclic")) == "cyclic" and str(r.get("pca_scope", "global")) == "global"
                and str(r.get("holdout", "cycle")) == "cycle" and str(r.get("excluded_subjects", "55")) == "55"
                and (str(r.get("protocol")) != "subseq" or fnum(r, "repeats", 10) == 10))

    order = {"fullcycle": 0, "subseq": 1, "subseq-all": 2, "kfold": 3}
    cov = {"pca": 0, "action": 1, "model": 2}
    runs.sort(key=lambda r: (order.get(str(r.get("protocol")), 9), not is_default(r),
                             cov.get(str(r.get("covariance")), 9), fnum(r, "alpha", 0), fnum(r, "mu", 0),
                             fnum(r, "D", 0), fnum(r, "b", 0), fnum(r, "d", 0), r["key"]))
    for r in runs:
        r["default"] = is_default(r)
    return runs


def is_default_run(r):
    """read_identify's default test on one run's attributes (the honest-protocol table)."""
    def fnum(k, default=float("nan")):
        try:
            return float(r.get(k, default))
        except (TypeError, ValueError):
            return default
    return (str(r.get("covariance")) == "pca" and fnum("alpha") == 1.0 and fnum("d", 10) == 10
            and fnum("b", 10) == 10 and fnum("mu", 0.05) == 0.05 and fnum("D", 40) == 40
            and str(r.get("boundary", "cyclic")) == "cyclic" and str(r.get("pca_scope", "global")) == "global"
            and str(r.get("holdout", "cycle")) == "cycle" and str(r.get("excluded_subjects", "55")) == "55"
            and str(r.get("method", "mean")) == "mean" and str(r.get("fusion_unit", "trial")) == "trial"
            and (str(r.get("protocol")) != "subseq" or fnum("repeats", 10) == 10))


def order_of_protocol(r):
    return {"fullcycle": 0, "subseq": 1, "subseq-all": 2, "kfold": 3}.get(str(r.get("protocol")), 9)


# ----------------------------------------------------------------------------------------------
# HTML


CSS = """
:root { --fg:#1d2327; --muted:#5d6a73; --accent:#1a5fb4; --bg:#f3f5f7; --card:#fff; --line:#dfe4e8;
        --good:#2e7d32; --warn:#b26a00; --bad:#c62828; }
* { box-sizing: border-box; }
html { scroll-padding-top: 56px; }
body { margin:0; font:15px/1.55 system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,sans-serif;
       color:var(--fg); background:var(--bg); }
header.top { background:#14213d; color:#fff; padding:26px 0 18px; }
header.top .wrap h1 { margin:0 0 6px; font-size:26px; font-weight:650; letter-spacing:.2px; }
header.top .wrap p { margin:2px 0; color:#cfd8e3; font-size:14px; }
header.top code { color:#fff; background:rgba(255,255,255,.12); }
.wrap { max-width:1240px; margin:0 auto; padding:0 22px; }
nav.toc { position:sticky; top:0; z-index:5; background:#fff; border-bottom:1px solid var(--line);
          box-shadow:0 1px 3px rgba(0,0,0,.05); }
nav.toc .wrap { display:flex; flex-wrap:wrap; gap:2px 4px; padding-top:8px; padding-bottom:8px; }
nav.toc a { color:var(--fg); text-decoration:none; padding:3px 10px; border-radius:14px; font-size:14px; }
nav.toc a:hover { background:#e8eef6; color:var(--accent); }
nav.toc a .n { color:var(--muted); font-size:12px; margin-right:4px; }
main { padding:22px 0 40px; }
section { background:var(--card); border:1px solid var(--line); border-radius:10px; padding:18px 26px 22px;
          margin:0 0 22px; }
section > h2 { margin:0 0 4px; font-size:21px; }
span.bad { color:#b00020; font-weight:600; }
section > h2 .spec { font-size:13px; color:var(--muted); font-weight:normal; margin-left:8px; }
h3 { font-size:16.5px; margin:22px 0 6px; }
p.lead { color:#39444c; margin:6px 0 12px; max-width:980px; }
p.note { color:var(--muted); font-size:13.5px; }
.missing { background:#fff8e6; border:1px solid #f1d48a; border-radius:6px; padding:8px 12px; color:#6a4d00;
           font-size:14px; margin:10px 0; }
.failed { background:#fdecea; border:1px solid #f5b7b1; border-radius:6px; padding:8px 12px; color:#8a1c12;
          font-size:13px; margin:10px 0; white-space:pre-wrap; font-family:ui-monospace,Menlo,Consolas,monospace; }
code, .mono { font-family:ui-monospace,"SF Mono",Menlo,Consolas,monospace; font-size:12.5px; background:#f0f2f4;
       padding:1px 4px; border-radius:3px; word-break:break-all; }
figure { margin:16px 0 8px; }
figure img { display:block; max-width:100%; height:auto; margin:0 auto; cursor:zoom-in; border-radius:4px; }
figcaption { color:var(--muted); font-size:13px; margin-top:6px; text-align:center; }
.stats { display:flex; flex-wrap:wrap; gap:10px; margin:12px 0 6px; }
.stat { border:1px solid var(--line); border-radius:8px; padding:8px 14px; min-width:118px; background:#fafbfc; }
.stat b { display:block; font-size:22px; font-weight:650; }
.stat span { color:var(--muted); font-size:12.5px; }
.tablewrap { overflow-x:auto; margin:8px 0; }
.tablewrap.scroll { max-height:460px; overflow-y:auto; border:1px solid var(--line); border-radius:6px; }
table { border-collapse:collapse; font-size:13.5px; }
th, td { padding:4px 8px; border-bottom:1px solid var(--line); text-align:right; vertical-align:top; }
th { background:#f5f7f9; font-weight:600; position:sticky; top:0; white-space:nowrap; }
td .pill { white-space:nowrap; }
td:first-child { white-space:nowrap; }
th.l, td.l { text-align:left; }
tr.default td { background:#f2f7ff; }
tr.total td { font-weight:600; border-top:2px solid #c9d1d8; }
td .barcell { display:flex; align-items:center; gap:6px; justify-content:flex-end; }
td .bar { display:inline-block; height:9px; border-radius:2px; background:#4a86c8; }
td .bar.mca { background:#e39a3b; }
.grid3 { display:grid; grid-template-columns:repeat(auto-fill, minmax(340px, 1fr)); gap:4px 18px; }
.grid3 figure { margin:8px 0; }
.grid3 figcaption { font-size:11.5px; }
.keyline { font-size:12px; color:var(--muted); word-break:break-all; }
details { margin:10px 0; }
details > summary { cursor:pointer; color:var(--accent); font-size:14px; }
dl.params { display:grid; grid-template-columns:max-content 1fr; gap:2px 14px; font-size:13.5px; margin:8px 0; }
dl.params dt { color:var(--muted); }
dl.params dd { margin:0; }
ol.howto li, ul.plain li { margin:3px 0; }
.pill { display:inline-block; font-size:11.5px; padding:0 7px; border-radius:9px; background:#e3ecf8;
        color:var(--accent); margin-left:6px; vertical-align:middle; }
#zoom { display:none; position:fixed; inset:0; background:rgba(15,20,25,.86); z-index:20; overflow:auto;
        cursor:zoom-out; padding:24px; }
#zoom img { display:block; margin:0 auto; background:#fff; max-width:none; }
#zoom.on { display:block; }
footer { color:var(--muted); font-size:13px; padding:0 0 30px; }
@media print { nav.toc { display:none; } section { break-inside:avoid-page; } body { background:#fff; } }
"""

# Runs before the page loads: records script errors; on load, checks every <img> decoded and
# writes the result onto <body> for headless checks; clicking a figure shows it at full size.
SCRIPT = """
(function () {
  var errors = [];
  window.addEventListener('error', function (e) {
    var t = e.target;
    errors.push(t && t.tagName ? ('resource failed: ' + (t.getAttribute('data-name') || t.tagName)) :
                (e.message || 'error'));
  }, true);
  window.addEventListener('load', function () {
    var imgs = document.images, broken = [], n = 0;
    for (var i = 0; i < imgs.length; i++) {
      var im = imgs[i];
      if (im.id === 'zoom-img') continue;
      n++;
      if (!im.complete || !(im.naturalWidth > 0)) broken.push(im.getAttribute('data-name') || ('#' + i));
    }
    var b = document.body;
    b.setAttribute('data-images', String(n));
    b.setAttribute('data-broken-images', String(broken.length));
    b.setAttribute('data-broken-list', broken.join(' '));
    b.setAttribute('data-js-errors', String(errors.length));
    b.setAttribute('data-js-error-list', errors.join(' | '));
    b.setAttribute('data-checked', '1');
    if (broken.length) console.error('gaitflow report: broken images: ' + broken.join(', '));
    var zoom = document.getElementById('zoom'), zimg = document.getElementById('zoom-img');
    if (!zoom || !zimg) return;
    document.addEventListener('click', function (ev) {
      var t = ev.target;
      if (t && t.tagName === 'IMG' && t.id !== 'zoom-img' && t.getAttribute('data-name')) {
        zimg.src = t.src; zimg.alt = t.alt; zoom.className = 'on';
      } else if (zoom.className === 'on' && (t === zoom || t === zimg)) {
        zoom.className = ''; zimg.removeAttribute('src');
      }
    });
    document.addEventListener('keydown', function (ev) {
      if (ev.key === 'Escape') { zoom.className = ''; zimg.removeAttribute('src'); }
    });
  });
})();
"""


class Page:
    def __init__(self, out_dir, link):
        self.out_dir = out_dir
        self.link = link
        self.parts = []
        self.nfig = 0
        self.placed = {}  # path -> number of the figure that embeds it

    def add(self, s):
        self.parts.append(s)

    def img_once(self, path, alt, key):
        """The figure at `path` the first time, then a link to it: several runs share a confusion
        figure when their matrices are the same (plot.confusion_groups), and the page embeds it once."""
        if path in self.placed:
            return ('<p class="note same">%s: the same confusion matrix as <a href="#fig-%d">the figure above</a> '
                    '(one figure for the runs its title names).</p>' % (esc(key), self.placed[path]))
        return self.img(path, alt, None, key)

    def img(self, path, alt, caption=None, key=None):
        self.nfig += 1
        self.placed.setdefault(path, self.nfig)
        name = os.path.basename(path)
        if self.link:
            src = esc(os.path.relpath(path, self.out_dir).replace(os.sep, "/"))
        else:
            with open(path, "rb") as fh:
                mime = "image/svg+xml" if name.endswith(".svg") else "image/png"
                src = "data:%s;base64,%s" % (mime, base64.b64encode(fh.read()).decode("ascii"))
        cap = ""
        if caption or key:
            cap = "<figcaption>%s%s</figcaption>" % (
                caption or "", ("<br><span class=\"keyline\">%s</span>" % esc(key)) if key else "")
        return ('<figure id="fig-%d"><img src="%s" alt="%s" data-name="%s" loading="eager" decoding="sync">%s</figure>'
                % (self.nfig, src, esc(alt), esc(name), cap))


GAIT_COLUMNS = ["cadence", "stride_length", "speed", "stance", "double_support"]
GAIT_LABEL = {"cadence": "cadence", "stride_length": "stride length", "speed": "speed", "stance": "stance",
              "double_support": "double support"}
GAIT_FORMAT = {"cadence": "%.1f", "stride_length": "%.2f", "speed": "%.2f", "stance": "%.1f",
               "double_support": "%.1f"}


def read_gait(f):
    """Per subject the mean over all strides of each parameter, the flags per trial, the stored
    limits and normal ranges (/gait/parameters) and the methods' agreement (/gait/agreement)."""
    g = {"trials": 0, "subjects": {}, "flags": [], "limits": {}, "agreement": [], "method": "", "difference": ""}
    if "gait/parameters/name" in f:
        p = f["gait/parameters"]
        for i, n in enumerate(p["name"][:]):
            g["limits"][text(n)] = (float(p["limit_low"][i]), float(p["limit_high"][i]), float(p["normal_low"][i]),
                                    float(p["normal_high"][i]), text(p["normal_source"][i]), text(p["unit"][i]))
    if "gait/agreement/side" in f:
        a = f["gait/agreement"]
        g["difference"] = text(attr(a, "difference", ""))
        for i in range(len(a["side"])):
            g["agreement"].append((text(a["side"][i]), text(a["kind"][i]), int(a["matched"][i]), int(a["unmatched"][i]),
                                   float(a["mean_ms"][i]), float(a["sd_ms"][i]), float(a["max_abs_ms"][i])))
    if "trials" not in f:
        return g
    sums = {}
    for t in sorted(f["trials"]):
        tg = f["trials"][t]
        if "gait" not in tg or "strides" not in tg["gait"]:
            continue
        st = tg["gait"]["strides"]
        g["trials"] += 1
        g["method"] = text(attr(tg["gait"], "events", ""))
        g["flags"].append((t, text(attr(tg["gait"], "flags", ""))))
        sub = int(attr(tg, "subject", 0))
        r = g["subjects"].setdefault(sub, {"trials": 0, "strides": 0, "mean": {}})
        r["trials"] += 1
        r["strides"] += len(st["side"])
        for name in GAIT_COLUMNS:
            if name in st:
                v = np.asarray(st[name][:], dtype=float)
                v = v[np.isfinite(v)]
                s_, n_ = sums.get((sub, name), (0.0, 0))
                sums[(sub, name)] = (s_ + float(v.sum()), n_ + len(v))
    for (sub, name), (s_, n_) in sums.items():
        g["subjects"][sub]["mean"][name] = s_ / n_ if n_ else float("nan")
    return g


def table(head, rows, cls=None, left=1, scroll=False, row_classes=None, align=None):
    """An HTML table; `align` ("llrr...") sets each column's alignment, else the first `left` are left."""
    if align is None:
        align = "l" * left + "r" * max(0, len(head) - left)

    def cell(tag, i, c):
        return '<%s class="l">%s</%s>' % (tag, c, tag) if i < len(align) and align[i] == "l" else \
            "<%s>%s</%s>" % (tag, c, tag)

    h = "".join(cell("th", i, c) for i, c in enumerate(head))
    body = []
    for n, r in enumerate(rows):
        rc = (row_classes[n] if row_classes else "") or ""
        tds = "".join(cell("td", i, c) for i, c in enumerate(r))
        body.append('<tr%s>%s</tr>' % (' class="%s"' % rc if rc else "", tds))
    return '<div class="tablewrap%s"><table%s><thead><tr>%s</tr></thead><tbody>%s</tbody></table></div>' % (
        " scroll" if scroll else "", ' class="%s"' % cls if cls else "", h, "".join(body))


def bar(x, cls=""):
    try:
        w = max(0.0, min(1.0, float(x))) * 56
    except (TypeError, ValueError):
        return "–"
    return '<span class="barcell">%s<span class="bar %s" style="width:%.0fpx"></span></span>' % (pct(x), cls, w)


def missing(what, command):
    return '<div class="missing">%s Make it with <code>%s</code>.</div>' % (what, esc(command))


def failures(results, section):
    s = ""
    for r in results:
        if r["error"] and r["section"] == section:
            s += '<div class="failed">figure %s%s failed:\n%s</div>' % (
                esc(r["fn"]), (" (" + esc(r["key"]) + ")") if r["key"] else "", esc(r["error"]))
    return s


def figures_of(results, fn):
    return [rec for r in results if r["fn"] == fn for rec in r["records"]]


def shown_by(results, fn):
    """{store key: figure path} of figure kind `fn`: every key a figure shows (runs with the same
    confusion matrix share one figure)."""
    return {key: path for r in results if r["fn"] == fn for key, path in r["shown"].items()}


def build(f, store, out_dir, results, link):
    page = Page(out_dir, link)
    S = os.path.basename(store)
    g_store = "gaitflow %%s --store %s" % S
    sections = []  # (id, title)
    glance = []  # (value, what) for the "at a glance" box

    def section(sid, title, spec=""):
        sections.append((sid, title))
        page.add('<section id="%s"><h2>%s%s</h2>' % (sid, esc(title), '<span class="spec">%s</span>' % esc(spec) if spec else ""))

    def end(show_failures=True):
        """Closes the section, after the figures of it that failed (unless shown already)."""
        if show_failures:
            page.add(failures(results, sections[-1][0]))
        page.add("</section>")

    def figs_or_missing(figures, what, command):
        """The figures ((fn, caption, alt) each); where the first drew nothing, says that `what`
        is missing and the command that makes it."""
        for fn, caption, alt in figures:
            figs(fn, caption, alt)
        if not figures_of(results, figures[0][0]):
            page.add(missing(what, command))

    def figs(fn, caption, alt):
        for base, key, path in figures_of(results, fn):
            page.add(page.img(path, alt, caption, key))

    # ---- data set
    d, gait, runs = store_reads(f)
    section("data", "Data set", "method.md §1-§3")
    page.add('<p class="lead">CMU motion-capture walking trials are read, turned into the 15-joint body model and '
             'the 36 direction cosines of its 12 limbs per frame (a <i>posture</i>), and cut into walking cycles: '
             'from one maximum of the angle between the legs (left leg behind) to the next. The partial cycles '
             'at the start and end of every trial are always discarded; any other discard points at a problem '
             'in the recording.</p>')
    if not d["trials"]:
        page.add(missing("This store holds no trials.", "gaitflow ingest --store %s --trials paper" % S))
    else:
        subjects = sorted(d["subjects"])
        nd = len(d["discarded"])
        incomplete = sum(1 for t in d["discarded"] if short_reason(t[3]).startswith("incomplete cycle"))
        glance.append(("%d / %d / %d" % (len(d["trials"]), len(subjects), d["cycles"]), "trials / subjects / cycles"))
        page.add('<div class="stats">%s</div>' % "".join(
            '<div class="stat"><b>%s</b><span>%s</span></div>' % (esc(v), esc(k)) for v, k in [
                (len(d["trials"]), "trials"), (len(subjects), "subjects"), (d["cycles"], "cycles kept"),
                (nd, "cycles discarded"), (format(d["postures"], ","), "postures"),
                ("%.0f fps" % d["fps"] if d["fps"] else "mixed", "frame rate"),
                (d.get("frame", "?"), "posture frame")]))
        figs("fig_dataset", "Kept cycles (green) and discarded ones by reason, per subject.", "cycles per subject")
        seg = figures_of(results, "fig_segmentation")
        if seg:
            page.add('<details><summary>Cycle segmentation of every trial (%d figures, one per subject)</summary>'
                     '<p class="note">The leg-angle signal cycle detection works on, its candidate maxima and the '
                     'kept (green) and discarded (grey: incomplete at an end; red: other reason, named) cycles.</p>'
                     % len(seg))
            figs("fig_segmentation", None, "cycle segmentation")
            page.add("</details>")
        elif "trials" in f and len(f["trials"]):
            page.add('<p class="note">No cycle-segmentation figures: this store was ingested before gaitflow '
                     'stored the leg-angle signal; re-ingest to get them.</p>')
        page.add(failures(results, "data"))
        rows, tot = [], {"trials": 0, "kept": 0, "frames": 0, "discarded": {}}
        fps = d["fps"] or 120.0
        for s in subjects:
            r = d["subjects"][s]
            why = "; ".join("%d %s" % (n, k) for k, n in sorted(r["discarded"].items())) or "–"
            ml = r["frames"] / r["kept"] if r["kept"] else 0
            rows.append(["S%02d" % s, r["trials"], r["kept"], format(r["frames"], ","),
                         "%.1f (%.2f s)" % (ml, ml / fps) if r["kept"] else "–", esc(why)])
            tot["trials"] += r["trials"]
            tot["kept"] += r["kept"]
            tot["frames"] += r["frames"]
            for k, n in r["discarded"].items():
                tot["discarded"][k] = tot["discarded"].get(k, 0) + n
        ml = tot["frames"] / tot["kept"] if tot["kept"] else 0
        rows.append(["all", tot["trials"], tot["kept"], format(tot["frames"], ","), "%.1f (%.2f s)" % (ml, ml / fps),
                     esc("; ".join("%d %s" % (n, k) for k, n in sorted(tot["discarded"].items())) or "–")])
        page.add("<h3>Cycles per subject</h3>")
        page.add(table(["subject", "trials", "cycles kept", "postures", "mean cycle length (frames)", "discarded (why)"],
                       rows, row_classes=[""] * (len(rows) - 1) + ["total"], align="lrrrrl"))
        if nd > incomplete:
            page.add('<p class="note"><b>%d</b> cycle(s) were discarded for a reason other than being incomplete at '
                     'a trial\'s ends; see the list below.</p>' % (nd - incomplete))
        else:
            page.add('<p class="note">Every discarded cycle is an incomplete one at the start or end of its trial '
                     '(expected: a recording starts and stops mid-stride).</p>')
        trows = [[esc(t["id"]), "S%02d" % t["subject"], esc(t["format"]), t["frames"], "%.2f" % (t["frames"] / t["fps"]),
                  t["kept"], esc(", ".join(t["discarded"]) or "–")] for t in d["trials"]]
        page.add("<details><summary>Every trial (%d)</summary>%s</details>" % (len(trows), table(
            ["trial", "subject", "format", "frames", "seconds", "cycles kept", "discarded"], trows, scroll=True,
            align="lllrrrl")))
        drows = [[esc(t), a, b, b - a, esc(why)] for t, a, b, why in d["discarded"]]
        page.add("<details><summary>Every discarded cycle (%d)</summary>%s</details>" % (len(drows), table(
            ["trial", "first frame", "stop frame", "frames", "reason"], drows, scroll=True, align="lrrrl")))
    end(show_failures=False)  # shown under its figure

    def joint_angles():
        """The joint-angle table and figure (gaitflow angles: per subject, over the sync's median phase)."""
        page.add("<h3>Joint angles</h3>")
        if "angles" in f and len(f["angles"]):
            for k in f["angles"]:
                g = f["angles"][k]
                if "mean" not in g or "subjects" not in g:
                    continue
                subjects = [int(x) for x in g["subjects"][:]]
                peak, rom = g["peak_knee_flexion"][:], g["range_of_motion"][:]
                rows_of = {}
                if "cycles/subject" in f:
                    cs = f["cycles/subject"][:]
                    for i, c in enumerate(g["cycles"][:]):
                        rows_of.setdefault(int(cs[int(c)]), []).append(i)
                rows = []
                for s_ in subjects:
                    idx = rows_of.get(s_, [])
                    if not idx:
                        continue
                    pk = peak[idx].ravel()
                    cell = lambda a: ("%.1f ± %.1f" % (np.nanmean(a), np.nanstd(a, ddof=1) if len(a) > 1 else 0.0)
                                      if np.isfinite(a).any() else "–")
                    rows.append(["%02d" % s_, str(len(idx)), cell(pk), cell(rom[idx, 0]), cell(rom[idx, 1]),
                                 cell(rom[idx, 2]), cell(rom[idx, 3]), cell(rom[idx, 4]), cell(rom[idx, 5])])
                page.add('<p class="note">Sagittal hip and knee flexion (ankle dorsiflexion where the trials have heel and '
                         'toe positions) of every kept cycle, warped onto the median cycle\'s phase by its sync path '
                         '(<code>/angles/%s</code>; method.md §9). Normal adult gait: peak knee flexion in swing about '
                         '60–65°, hip range of motion about 40–45°; on the two paper trials with C3D files the CMU '
                         'skeleton\'s hip sweeps 16–26° further than the markers of the same strides (method.md §9), '
                         'so large hip ranges here are the skeleton fits\'.</p>' % esc(k))
                page.add(table(["subject", "cycles", "peak knee flexion (deg)", "hip ROM L", "hip ROM R", "knee ROM L",
                                "knee ROM R", "ankle ROM L", "ankle ROM R"], rows, left=1))
            figs("fig_joint_angles", "Hip and knee flexion per subject over the synchronised cycle, mean ± 1 s.d. of "
                 "its cycles.", "joint angles per subject")
        else:
            page.add(missing("This store has no joint angles.", g_store % "angles"))

    # ---- gait parameters (method.md "Gait events and spatio-temporal parameters")
    if gait["trials"] or figures_of(results, "fig_gait_events") or ("angles" in f and len(f["angles"])):
        section("gait", "Gait parameters", "method.md, Gait events and spatio-temporal parameters")
        page.add('<p class="lead">Heel strikes and toe offs per foot from the kinematics by two published methods '
                 '(Zeni et al. 2008: heel and toe relative to the pelvis along the direction of travel; O\'Connor '
                 'et al. 2007: the foot centre\'s vertical velocity), and the spatio-temporal parameters of every '
                 'stride from the %s events, beside published normal ranges of healthy adults.</p>'
                 % esc(gait["method"] or "first method's"))
        lim = gait["limits"]
        head = ["subject", "trials", "strides"]
        rows = []
        for sub in sorted(gait["subjects"]):
            r = gait["subjects"][sub]
            cells = ["S%02d" % sub, r["trials"], r["strides"]]
            for name in GAIT_COLUMNS:
                v = r["mean"].get(name, float("nan"))
                lo, hi = lim.get(name, (None, None, None, None))[:2]
                bad = lo is not None and v == v and (v < lo or v > hi)
                cells.append(('<span class="bad">%s ⚑</span>' if bad else "%s") % GAIT_FORMAT[name] % v
                             if v == v else "–")
            rows.append(cells)
        normal = ["normal adult range", "", ""]
        for name in GAIT_COLUMNS:
            n = lim.get(name)
            normal.append("%s–%s (%s)" % (GAIT_FORMAT[name] % n[2], GAIT_FORMAT[name] % n[3], esc(n[4]))
                          if n and n[2] == n[2] else "–")
        rows.append(normal)
        head += ["%s (%s)" % (GAIT_LABEL[n], esc(lim[n][5])) if n in lim else GAIT_LABEL[n] for n in GAIT_COLUMNS]
        page.add("<h3>Per subject (mean over strides)</h3>")
        page.add(table(head, rows, row_classes=[""] * (len(rows) - 1) + ["total"], align="lrr" + "r" * len(GAIT_COLUMNS)))
        page.add('<p class="note">Normal ranges: Perry &amp; Burnfield, <i>Gait Analysis: Normal and Pathological '
                 'Function</i>, 2nd ed., SLACK 2010 (stance ≈ 60% and swing ≈ 40% of the cycle, two double-support '
                 'periods of ≈ 10%; its free-walking means, cadence ≈ 113 steps/min and stride ≈ 1.41 m, are quoted '
                 'from memory, unconfirmed); Bohannon &amp; Andrews 2011, Physiotherapy 97:182–189 (normal walking '
                 'speed per sex and decade, means 0.94–1.43 m/s; 1.2–1.5 m/s for adults under 60 is our reading). '
                 'Stance and double support from Zeni\'s events run about 4% and 8% above those from '
                 'O\'Connor\'s for 10 of the 12 paper subjects '
                 '(<code>ingest --gait-events oconnor</code>), which on the C3D markers of 02_01 and '
                 '07_01 give 60–61% and 21–22% (method.md, Gait events). ⚑ marks a value outside the '
                 'physiological limits (method.md).</p>')
        flagged = [(t, fl) for t, fl in gait["flags"] if fl]
        page.add('<p class="note">Trials flagged outside physiological limits: %s.</p>'
                 % (esc("; ".join("%s: %s" % x for x in flagged)) if flagged else "none"))
        if gait["agreement"]:
            arows = [[esc(a[0]), esc(a[1].replace("_", " ")), a[2], a[3]] +
                     ["%.1f" % v if v == v else "–" for v in a[4:]] for a in gait["agreement"]]
            page.add("<h3>Agreement of the two event methods (%s)</h3>" % esc(gait["difference"]))
            page.add(table(["side", "event", "matched", "unmatched", "mean (ms)", "s.d. (ms)", "max |d| (ms)"],
                           arows, align="llrrrrr"))
        figs("fig_gait_events", None, "gait events")
        joint_angles()
        end()

    # ---- PCA
    section("pca", "PCA space Ω", "method.md §4")
    page.add('<p class="lead">One principal-component analysis over every posture of the training cycles gives the '
             'space Ω shared by all models. A posture ψ (36 cosines) is represented by its first <i>b</i> scores '
             'ψ̃ = [e<sub>1</sub>..e<sub>b</sub>]<sup>T</sup>(ψ − ψ̄). The curve shows how much of the postures\' '
             'variance the first <i>b</i> components keep; the dashed line marks the <i>b</i> used.</p>')
    if "pca/explained_variance_ratio" in f:
        figs("fig_pca_variance", "Explained variance per component and cumulative.", "PCA explained variance")
        r = np.cumsum(np.asarray(f["pca/explained_variance_ratio"][:], dtype=float))
        k = min(12, len(r))
        b_used = [int(attr(f["sync"][x], "b", 0)) for x in f["sync"]] if "sync" in f else []
        if b_used and 1 <= b_used[0] <= len(r):
            glance.append(("%.1f%%" % (100 * r[b_used[0] - 1]), "posture variance kept by b = %d PCA dims" % b_used[0]))
        page.add(table(["b"] + [str(i + 1) for i in range(k)],
                       [["cumulative explained variance"] + ["%.1f%%" % (100 * r[i]) for i in range(k)]]))
    else:
        page.add(missing("This store has no PCA space yet.", g_store % "sync"))
    end()

    # ---- Sync
    section("sync", "Synchronisation", "method.md §5-§7")
    page.add('<p class="lead">Each cycle\'s PCA scores are resampled by cubic splines to <i>F</i> frames, so all '
             'cycles share one normalised time axis p/F. Cycles still differ in timing within the stride; the '
             'DSI dynamic-programming matcher finds, for every ordered pair of cycles, the disparity path '
             '(a time shift per frame, |d| ≤ D, penalty μ per change) that best aligns one onto the other. The '
             '<b>median</b> cycle, the one closest to all others, becomes the time pattern, and every cycle is '
             'synchronised to it. Left column: before; right column: after — the curves collapse onto the '
             'pattern (black).</p>')
    if "sync" in f and len(f["sync"]):
        rows = []
        labels = plot.cycle_labels(f)
        for k in f["sync"]:
            g = f["sync"][k]
            scope = attr(g, "scope", "?")
            if scope == "all" and "median" in g:
                n = g["cycles"].shape[0] if "cycles" in g else "?"
                m = int(g["median"][()])
                row = int(g["cycles"][m]) if "cycles" in g else m
                med = "%s cycle %d" % (labels[row][0], labels[row][2]) if labels else "row %d" % row
                if not any(w == "median (time pattern) cycle" for _, w in glance):
                    glance.append((med, "median (time pattern) cycle"))
            else:
                subs = [s for s in g if isinstance(g[s], h5py.Group)]
                n = sum(g[s]["cycles"].shape[0] for s in subs if "cycles" in g[s])
                med = "%d subject sets, one median each" % len(subs)
            rows.append(['<span class="mono">%s</span>' % esc(k), esc(scope), num(attr(g, "b", "?")), num(attr(g, "mu", "?")),
                         num(attr(g, "D", "?")), num(attr(g, "F", "?")), esc(attr(g, "boundary", "?")), n, esc(med)])
        page.add(table(["/sync/&lt;key&gt;", "scope", "b", "μ", "D", "F", "boundary", "cycles", "median (pattern)"], rows,
                       align="llrrrrlrl"))
        figs_or_missing([
            ("fig_sync_before_after", "The first PCA dimensions of every cycle over the normalised gait cycle, "
             "before and after synchronisation to the median (black); colour = subject.",
             "synchronisation before and after"),
            ("fig_sync_pair", "One typical cycle (its distance from the pattern is the median distance) and the "
             "median cycle in PC1 and PC2, before and after synchronisation; thin lines join matched frames.",
             "synchronised pair"),
            ("fig_disparity_path", "The disparity path Δ(p) of that pair among every cycle's path, and the same "
             "path over the frame-to-frame distance of the two cycles.", "disparity path"),
            ("fig_distance_matrix", "Synchronisation distance D(n,m) of every ordered pair, grouped by subject: "
             "dark blocks on the diagonal mean a subject's cycles are closer to each other than to others'.",
             "DSI distance matrix"),
        ], "No synchronisation of scope <i>all</i> (the before/after figure needs one).", g_store % "sync" + " --scope all")
    else:
        page.add(missing("This store has no synchronised sets.", g_store % "sync" + " --scope all"))
    end()

    # ---- Model
    section("model", "Action model", "method.md §8")
    page.add('<p class="lead">From the synchronised cycles the action model Γ keeps, at every phase t of the cycle, '
             'the mean performance Ψ̄<sub>t</sub>, the standard deviation σ<sub>t</sub> of each PCA dimension '
             '(shaded: ±1σ and ±3σ; a walk outside ±3σ is unusual) and the unit direction of motion '
             'v̄<sub>t</sub> over the last <i>d</i> postures. The 3-D view follows the mean through the first three '
             'dimensions with the direction vectors as arrows; the stick figures are the mean postures at six '
             'phases, reconstructed from Ω. A model is learnt for the whole action and one per subject.</p>')
    if "models" in f and len(f["models"]):
        rows = []
        for k in f["models"]:
            g = f["models"][k]
            subs = list(g)
            nc = [int(attr(g[s], "n_cycles", 0)) for s in subs]
            rows.append(['<span class="mono">%s</span>' % esc(k), esc(attr(g, "sync", "?")), num(attr(g, "d", "?")),
                         esc(attr(g, "ends", "?")), ", ".join(esc(s) for s in subs) if len(subs) <= 3 else "%d subjects" % len(subs),
                         sum(nc)])
        page.add(table(["/models/&lt;key&gt;", "sync", "d", "ends", "models", "cycles"], rows, align="llrllr"))
        figs_or_missing([
            ("fig_model_mean_sigma", "Mean performance Ψ̄<sub>t</sub> with ±1σ and ±3σ bands per PCA dimension.",
             "action model mean and sigma"),
            ("fig_model_3d", "The mean performance in PC1-3 with the direction vectors v̄<sub>t</sub>, and the "
             "postures at six phases as stick figures.", "action model in 3D with stick figures"),
            ("fig_subject_models", "Each subject's own mean performance against the action model.", "subject models"),
        ], "No whole-action model (scope all).", g_store % "train" + " --scope all")
    else:
        page.add(missing("This store has no models.", g_store % "train" + " --scope all"))
    end()

    # ---- Analysis
    section("analysis", "Gait analysis", "method.md §9")
    page.add('<p class="lead">With every performance on the model\'s time pattern, walks can be compared phase by '
             'phase: the world-frame direction cosines of chosen limbs (x, y = up, z), the angle between '
             'corresponding limbs of two performances, and how far a performance is from the model in units of '
             'σ<sub>t</sub> (about √b for a typical cycle).</p>')
    if "analysis" in f and len(f["analysis"]):
        for k in f["analysis"]:
            g = f["analysis"][k]
            if "angles" not in g or "pairs" not in g:
                continue
            ang = g["angles"][:]
            pairs = g["pairs"][:]
            P = g["cosines"].shape[0] if "cosines" in g else int(pairs.max() + 1)
            perfs = plot.perf_labels(g, f, P)
            limbs = plot.limb_names(g, ang.shape[1])
            rows = []
            for q in range(ang.shape[0]):
                for li in range(ang.shape[1]):
                    a = ang[q, li]
                    F = len(a)
                    rows.append([esc(limbs[li].replace("_", " ")), esc("%s vs %s" % (perfs[pairs[q][0]], perfs[pairs[q][1]])),
                                 "%.1f" % a.max(), "%.2f" % (int(np.argmax(a)) / F), "%.1f" % a.mean()])
            dev = ""
            if "deviation_norm" in g:
                dn = g["deviation_norm"][:]
                dev = " Mean deviation from the action model: " + ", ".join(
                    "%s %.2f σ" % (esc(perfs[i]), dn[i].mean() / np.sqrt(g["deviation"].shape[2] if "deviation" in g else 1))
                    for i in range(dn.shape[0])) + " (per dimension)."
            page.add('<h3>%s</h3><p class="note">model <code>%s</code>.%s</p>' % (
                esc(", ".join(perfs)), esc(attr(g, "model", "?")), dev))
            page.add("<details><summary>Angle between corresponding limbs, per pair (%d rows)</summary>%s</details>" % (
                len(rows), table(["limb", "pair", "max (deg)", "at phase p/F", "mean (deg)"], rows, left=2)))
        figs("fig_analysis_cosines", "Direction cosines of each analysed limb (rows) and axis (columns) over the "
             "synchronised cycle, one colour per performance.", "analysis direction cosines")
        figs("fig_analysis_angles", "Angle between corresponding limbs for each pair of performances, and each "
             "performance's deviation from the action model.", "analysis angles and deviation")
    else:
        page.add(missing("This store has no gait analysis.",
                         g_store % "analyze" + " --cycles 02_01:0,05_01:0,07_02:0"))
    page.add('<p class="note">Joint angles (hip, knee, ankle over the synchronised phase): in <a href="#gait">Gait parameters</a>.</p>')
    end()

    # ---- Identification
    members = sweep_members(f)
    run_by_key = {r["key"]: r for r in runs}
    section("identify", "Gait identification", "method.md §10")
    page.add('<p class="lead">Who is walking? Every test cycle (or window of <i>d</i> postures) is scored against '
             'every subject\'s model by log S = −D<sub>M</sub> + α·log((v̄<sub>a</sub>·v̄<sub>b</sub>+1)/2): a '
             'Mahalanobis distance in Ω (covariance <i>pca</i>: the PCA eigenvalues; <i>model</i>/<i>action</i>: '
             'σ<sub>t</sub>² of a model) plus α times a direction-agreement term. The best score names the '
             'subject. The tested cycle is always removed from its subject\'s model (leave-one-out). '
             '<b>fullcycle</b>: each whole cycle once; <b>subseq</b>: R repetitions of one random test cycle per '
             'subject, every window scored; <b>subseq-all</b>: every cycle\'s windows; <b>kfold</b>: K folds of cycles, each tested against models '
             'learnt without it. A confusion matrix row is a '
             'true subject, in percent of its tests; the diagonal is the per-subject accuracy. Subjects with few '
             'cycles (n) have little to learn from once one is left out.</p>')
    if not runs:
        page.add(missing("This store has no identification results.", g_store % "identify" + " --protocol fullcycle"))
    else:
        heat = shown_by(results, "fig_confusion")
        for r in runs:
            if r["default"]:
                glance.append((pct(r["accuracy"]), "identified correctly, %s (default parameters; mean per subject %s)"
                               % (r.get("protocol", "?"), pct(r["mean_class_accuracy"]))))
        rows, rcls = [], []
        for i, r in enumerate(runs):
            r["anchor"] = "id-%d" % i
            rows.append(['<a href="#%s">%s</a>%s' % (r["anchor"], esc(r.get("protocol", "?")),
                                                     '<span class="pill">default</span>' if r["default"] else ""),
                         esc(r.get("covariance", "?")), num(r.get("alpha", "?")), num(r.get("d", "?")),
                         esc(r.get("pca_scope", "?")), esc(r.get("holdout", "?")),
                         num(r.get("folds", "?")) if r.get("protocol") == "kfold" else num(r.get("repeats", "?")),
                         num(r.get("b", "?")), num(r.get("mu", "?")), num(r.get("D", "?")),
                         r["subjects"] if r["subjects"] is not None else "?",
                         format(r["tests"], ",") if r["tests"] is not None else "?",
                         bar(r["accuracy"]), bar(r["mean_class_accuracy"], "mca"),
                         "%.2f" % float(r["seconds"]) if r.get("seconds") is not None else "–"])
            rcls.append("default" if r["default"] else "")
        page.add("<h3>All runs</h3>")
        page.add(table(["protocol", "covariance", "α", "d", "PCA scope", "holdout", "R / K", "b", "μ", "D", "subjects",
                        "tests", "accuracy", "per subject", "seconds"], rows, row_classes=rcls,
                       align="llrrllrrrrrrrrr", scroll=len(rows) > 30))
        page.add('<p class="note">Highlighted: the default parameters (covariance pca, α = 1, d = 10, b = 10, '
                 'μ = 0.05, D = 40, global PCA, the tested cycle held out). <i>accuracy</i> counts every test; <i>per subject</i> averages the diagonal, '
                 'so subjects with many cycles do not dominate it. Runs excluded subjects %s.</p>'
                 % esc(", ".join(sorted({str(r.get("excluded_subjects", "")) or "none" for r in runs}))))
        # The honest protocols next to the paper's (issue 17): the default parameters, every holdout.
        hold_label = {"cycle": "paper (cycle held out)", "trial": "trial-disjoint", "speed": "speed-stratified",
                      "xformat": "cross-format trial-disjoint"}
        hold_order = {"cycle": 0, "trial": 1, "speed": 2, "xformat": 3}

        def default_but_holdout(r):
            q = dict(r)
            q["holdout"] = "cycle"
            return is_default_run(q)
        side = [r for r in runs if default_but_holdout(r)]
        side.sort(key=lambda r: (order_of_protocol(r), hold_order.get(str(r.get("holdout", "cycle")), 9)))
        if any(str(r.get("holdout", "cycle")) != "cycle" for r in side):
            page.add("<h3>Honest protocols, side by side with the paper's</h3>")
            def fused(r):
                if r.get("trial_accuracy") is None:
                    return "–"
                return "%s, %s: %s / %s" % (r["trials"], esc(r.get("fusion", "?")), pct(r["trial_accuracy"]),
                                            pct(r["trial_mean_class_accuracy"]))
            page.add(table(["protocol", "holdout", "tests", "accuracy", "per subject",
                            "trials, fusion: accuracy / per subject", "not testable (candidates only)"],
                           [[esc(r.get("protocol", "?")), esc(hold_label.get(str(r.get("holdout")), r.get("holdout"))),
                             format(r["tests"], ",") if r["tests"] is not None else "?", bar(r["accuracy"]),
                             bar(r["mean_class_accuracy"], "mca"), fused(r), esc("; ".join(r["not_testable"])) or "–"]
                            for r in side], align="llrrrrl"))
            page.add('<p class="note">Default parameters. <i>trial-disjoint</i>: the tested cycle\'s whole trial '
                     'leaves its model; <i>speed-stratified</i>: each subject\'s slower trials are tested against a '
                     'model of its faster ones; <i>cross-format</i>: the BVH/C3D readings of a trial are tested '
                     'against models without its AMC cycles. Every subject stays a candidate; <i>per subject</i> '
                     'averages the tested subjects (method.md §10).</p>')
        page.add("<h3>Confusion matrices</h3>")
        in_sweeps = {key for keys in members.values() for key in keys}
        moved = [r for r in runs if r["key"] in in_sweeps and not r["default"]]
        if moved:
            page.add('<p class="note">%d run(s) made by sweeps have their heatmaps with their sweep, under '
                     '<a href="#sweeps">Parameter sweeps</a>.</p>' % len(moved))
        current = None
        for r in runs:
            if r in moved:
                continue
            proto = str(r.get("protocol", "?"))
            if proto != current:
                if current is not None:
                    page.add("</div>")
                page.add('<h3 class="proto">%s</h3><div class="grid3">' % esc(proto))
                current = proto
            page.add('<div id="%s">' % r["anchor"])
            if r["key"] in heat:
                page.add(page.img_once(heat[r["key"]], "confusion matrix " + r["key"], r["key"]))
            else:
                page.add('<div class="missing">No heatmap for %s.</div>' % esc(r["key"]))
            page.add("</div>")
        if current is not None:
            page.add("</div>")
    end()

    # ---- Open set
    section("openset", "Open-set identification", "method.md \"Open-set identification\"")
    page.add('<p class="lead">Who is walking, if anyone we know? Every subject of the training set with at least two '
             'cycles is enrolled. <b>Genuine</b> queries are trial-disjoint: a whole trial is left out of its '
             'subject\'s model and its cycles are scored against every model. <b>Impostor</b> queries leave one '
             'subject out (all its cycles against the other subjects\' models) or are <b>strangers</b>: trials of '
             'subjects never enrolled. A query is accepted when its statistic (the best score, raw or normalised) '
             'reaches the threshold, calibrated on the training data alone (genuine against leave-one-subject-out; '
             'strangers never calibrate), and is otherwise <i>unknown</i>. A trial\'s scores are the mean of its '
             'cycles\'.</p>')
    okeys = [k for k in f["openset"] if isinstance(f["openset"][k], h5py.Group)] if "openset" in f else []
    if not okeys:
        page.add(missing("This store has no open-set evaluation.", g_store % "openset" + " --strangers DIR"))
    for k in okeys:
        g = f["openset"][k]
        rows = []
        for nm in [x for x in g if isinstance(g[x], h5py.Group)]:
            m = g[nm]
            for lev in ("cycle", "trial"):
                if lev + "_eer" not in m.attrs:
                    continue
                st = ("stranger_" + lev) in m
                cmc = np.asarray(m["cmc_" + lev][:], dtype=float) if "cmc_" + lev in m else []
                rows.append([esc(nm) + (" (default)" if nm == text(attr(g, "default_norm", "")) else ""), lev,
                             pct(float(m.attrs[lev + "_eer"])), pct(float(m.attrs[lev + "_eer_training"])),
                             "%.4g" % float(m.attrs[lev + "_threshold"]), pct(float(m.attrs[lev + "_genuine_named"])),
                             pct(float(m.attrs[lev + "_loso_rejected"])),
                             pct(float(m.attrs[lev + "_stranger_rejected"])) if st else "–",
                             " ".join("%.0f" % (100 * c) for c in cmc)])
        page.add('<p class="note">%d enrolled subjects; genuine %s cycles / %s trials, leave-one-subject-out %s / %s; '
                 'thresholds at %s. Key <code>%s</code>.</p>' % (
                     len(g["subjects"]), attr(g, "genuine_cycles", "?"), attr(g, "genuine_trials", "?"),
                     attr(g, "loso_cycles", "?"), attr(g, "loso_trials", "?"), esc(text(attr(g, "calibration", "?"))),
                     esc(k)))
        page.add(table(["normalisation", "level", "EER (all impostors)", "EER (training)", "threshold",
                        "genuine named", "LOSO unknown", "strangers unknown", "CMC rank 1..5 (%)"], rows, left=2))
    figs("fig_openset", "Left: the statistic of genuine, leave-one-subject-out and stranger trials with the calibrated "
         "threshold. Middle: the DET curve of each score normalisation. Right: the CMC curve.", "open-set figure")
    end()

    # ---- Sweeps
    section("sweeps", "Parameter sweeps")
    page.add('<p class="lead">A sweep runs the identification over a grid of parameters (μ, D, b, F, α, d, ...) and '
             'stores one row per run. The plots show accuracy against each swept parameter: the faint dots are the '
             'single runs, the line the mean over the other parameters\' values.</p>')
    keys = list(f["sweeps"]) if "sweeps" in f else []
    if not keys:
        page.add(missing("This store has no sweeps.", g_store % "sweep"))
    sweep_figs = {key: path for _, key, path in figures_of(results, "fig_sweep")}
    heat = shown_by(results, "fig_confusion")
    shown = {"protocol", "grid", "points", "best_point", "description"}
    for k in keys:
        g = f["sweeps"][k]
        if not isinstance(g, h5py.Group):
            continue
        n, params, res = sweep_columns(g)
        sw = swept(params, str(attr(g, "columns", "")).split(","))
        fixed = {p: v[0] for p, v in params.items() if p not in sw and len(v)}
        page.add('<h3>%s</h3>' % esc(k))
        meta = [(a, attr(g, a)) for a in ("protocol", "grid", "points", "best_point") if a in g.attrs]
        if fixed:
            meta.append(("fixed parameters", ", ".join("%s = %s" % (p, num(v)) for p, v in fixed.items())))
        if meta:
            page.add('<dl class="params">%s</dl>' % "".join("<dt>%s</dt><dd>%s</dd>" % (esc(a), esc(num(v))) for a, v in meta))
        rest = [(a, attr(g, a)) for a in g.attrs if a not in shown]
        if rest or "description" in g.attrs:
            page.add('<details><summary>All attributes of /sweeps/%s</summary><dl class="params">%s</dl></details>' % (
                esc(k), "".join("<dt>%s</dt><dd>%s</dd>" % (esc(a), esc(num(v)))
                                for a, v in [("description", attr(g, "description"))] * ("description" in g.attrs) + rest)))
        if k in sweep_figs:
            page.add(page.img(sweep_figs[k], "sweep " + k, "Accuracy against each swept parameter (%d runs)." % n, k))
        cols = list(sw) + [c for c in RESULT_COLUMNS if c in res]
        best = -1
        if "accuracy" in res and n:
            acc = np.asarray(res["accuracy"], dtype=float)
            best = int(attr(g, "best_point", -1)) if 0 <= int(attr(g, "best_point", -1)) < n else int(np.nanargmax(acc))
        keys_of = [text(x) for x in res["identify_key"]] if "identify_key" in res else []
        rows, rc = [], []
        for i in range(n):
            row = []
            for c in cols:
                v = (sw.get(c) if c in sw else res[c])[i]
                row.append(pct(v) if c in ("accuracy", "mean_class_accuracy") else
                           ("%.2f" % float(v) if c == "seconds" else esc(num(v))))
            if keys_of:
                r = run_by_key.get(keys_of[i])
                row.append('<a href="#%s">heatmap</a>' % r["anchor"] if r and "anchor" in r else "–")
            rows.append(row)
            rc.append("default" if i == best else "")
        heads = {"accuracy": "accuracy", "mean_class_accuracy": "mean per-subject", "seconds": "seconds",
                 "tests": "tests"}
        align = "".join("l" if c in sw and sw[c].dtype == object else "r" for c in cols) + ("l" if keys_of else "")
        if n:
            if best >= 0:
                glance.append((pct(res["accuracy"][best]), "best accuracy of sweep %s (%s)" % (
                    k, ", ".join("%s = %s" % (c, num(sw[c][best])) for c in sw))))
            page.add(table([esc(heads.get(c, c)) for c in cols] + (["run"] if keys_of else []), rows,
                           scroll=n > 16, row_classes=rc, align=align))
            if best >= 0:
                page.add('<p class="note">Highlighted: the most accurate run.</p>')
        else:
            page.add('<div class="missing">/sweeps/%s holds no rows.</div>' % esc(k))
        mine = [run_by_key[x] for x in dict.fromkeys(keys_of) if x in run_by_key and not run_by_key[x]["default"]]
        if mine:
            page.add('<details><summary>Confusion matrices of this sweep\'s %d runs</summary><div class="grid3">' % len(mine))
            for r in mine:
                page.add('<div id="%s">%s</div>' % (r["anchor"], page.img_once(heat[r["key"]], "confusion matrix " + r["key"],
                                                                               r["key"]) if r["key"] in heat else ""))
            page.add("</div></details>")
    end()

    # ---- other figures (plot.py functions this report does not know yet)
    other = [r for r in results if r["section"] == "other" and (r["records"] or r["error"])]
    if other:
        section("other", "Other figures")
        for r in other:
            for base, key, path in r["records"]:
                page.add(page.img(path, base, esc(base), key))
        end()

    # ---- about
    section("about", "About this store")
    root = {a: attr(f, a) for a in f.attrs}
    groups = []
    for gname in ("trials", "cycles", "postures", "pca", "sync", "models", "analysis", "angles", "identify", "openset",
                  "sweeps"):
        if gname in f:
            members = list(f[gname]) if isinstance(f[gname], h5py.Group) else []
            groups.append("<li><code>/%s</code> — %d member(s)%s</li>" % (
                gname, len(members), (": " + ", ".join("<code>%s</code>" % esc(m) for m in members[:6]) +
                                      (" …" if len(members) > 6 else "")) if gname not in ("trials",) else ""))
    page.add('<dl class="params">%s</dl>' % "".join("<dt>%s</dt><dd>%s</dd>" % (esc(k), esc(num(v))) for k, v in sorted(root.items())))
    page.add('<ul class="plain">%s</ul>' % "".join(groups))
    page.add('<p class="note">Every group, dataset, shape, unit and attribute of the store is described in '
             '<code>docs/store.md</code>; <code>examples/read_store.py</code> reads the results with h5py. '
             'Remake this page with <code>gaitflow report --store %s --out DIR</code>; the figures are also in '
             '<code>DIR/figures/</code>.</p>' % esc(S))
    end(show_failures=False)

    intro = ('<section id="glance"><h2>At a glance</h2><p class="lead">How this page reads: walking trials become '
             'postures and cycles (1), postures are compressed to a few PCA dimensions (2), all cycles are aligned '
             'in time to a median cycle (3), and the aligned cycles give a statistical model of walking: mean, '
             'spread and direction at every phase (4). The model serves two uses: comparing two people\'s walks '
             'phase by phase (5) and naming who walks (6), whose accuracy depends on the parameters (7).</p>'
             '<div class="stats">%s</div></section>' % "".join(
                 '<div class="stat"><b>%s</b><span>%s</span></div>' % (esc(v), esc(w)) for v, w in glance))
    page.parts.insert(0, intro)
    toc = "".join('<a href="#%s"><span class="n">%d</span>%s</a>' % (sid, i + 1, esc(t)) for i, (sid, t) in enumerate(sections))
    return page, toc, root


def render(store, out_dir, results, link):
    with h5py.File(store, "r") as f:
        page, toc, root = build(f, store, out_dir, results, link)
    now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    producer = root.get("producer", "?")
    csp = ("default-src 'none'; img-src data:%s; style-src 'unsafe-inline'; script-src 'unsafe-inline'"
           % (" 'self' file:" if link else ""))
    head = ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<meta http-equiv="Content-Security-Policy" content="%s">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            '<title>gaitflow report: %s</title><style>%s</style><script>%s</script></head>'
            % (csp, esc(os.path.basename(store)), CSS, SCRIPT))
    top = ('<body data-report="gaitflow"><header class="top"><div class="wrap"><h1>gaitflow report</h1>'
           '<p>Gait analysis and identification from 3D motion capture: an action-specific model of walking '
           '(Rius, Gonzàlez, Mozerov, Roca, <i>Automatic Learning of 3D Pose Variability in Walking Performances '
           'for Gait Analysis</i>), on CMU walking trials.</p>'
           '<p>Store <code>%s</code> · produced by %s · page made %s · click a figure to see it at full size</p>'
           '</div></header><nav class="toc"><div class="wrap">%s</div></nav><main><div class="wrap">'
           % (esc(os.path.abspath(store)), esc(producer), esc(now), toc))
    tail = ('</div></main><footer><div class="wrap">gaitflow report · %d figures · no network resources</div></footer>'
            '<div id="zoom" title="click or Esc to close"><img id="zoom-img" alt=""></div></body></html>\n'
            % page.nfig)
    return [head, top] + page.parts + [tail]  # written piece by piece: the page is 10 MB of base64


def open_checked(store):
    """The store opened for reading, or None after saying on stderr why it is not a gaitflow store."""
    try:
        f = h5py.File(store, "r")
    except OSError as e:
        print("report: %s: cannot read the store as HDF5 (%s)" % (store, e), file=sys.stderr)
        return None
    if text(attr(f, "schema", "")) != "gaitflow":
        print("report: %s: not a gaitflow store (no schema = \"gaitflow\")" % store, file=sys.stderr)
        f.close()
        return None
    return f


def serve(args, store, figdir, drawer):
    """--serve (`gaitflow paper`): the figures are drawn while the caller still computes. Each line
    on stdin `draw SECTION[,SECTION...]` says that the store now holds what those report sections
    show: their figures are drawn from it at once (in the background). `finish` draws the rest and
    ends the drawing; an end of input before it (the caller failed) draws nothing more and writes
    no page (exit 3). Returns the results, or the exit status."""
    drawn = set()

    def draw(sections):
        f = open_checked(args.store)
        if f is None:
            return False
        with f:  # the figures without keys at once, then those whose keys are read from the store
            drawer.submit(figure_tasks(f, store, figdir, args.format, args.dpi, sections, keyed=False))
            drawer.submit(figure_tasks(f, store, figdir, args.format, args.dpi, sections, keyed=True))
        drawn.update(sections)
        return True

    for line in sys.stdin:
        cmd, _, rest = line.strip().partition(" ")
        if cmd == "draw":
            todo = set(x for x in rest.split(",") if x) - drawn
            if todo and not draw(todo):
                return 2
        elif cmd == "finish":
            break
    else:
        return 3
    if not draw({fg.section for fg in plot.FIGURES} - drawn):
        return 2
    return None


def write_timings(path, timings):
    """NAME SECONDS per line (`gaitflow paper` reads them)."""
    tmp = path + ".tmp.%d" % os.getpid()
    with open(tmp, "w", encoding="utf-8") as fh:
        for k, v in timings.items():
            fh.write("%s %.6f\n" % (k, v))
    os.replace(tmp, path)


def main(argv=None):
    ap = plot.store_parser("Write a self-contained HTML report of a gaitflow store.")
    ap.add_argument("--out", required=True, help="output directory (report.html, figures/)")
    ap.add_argument("--link", action="store_true", help="refer to the files in DIR/figures/ instead of embedding them")
    ap.add_argument("--jobs", type=int, default=min(8, os.cpu_count() or 1), help="figure-drawing processes")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    ap.add_argument("--serve", action="store_true",
                    help="draw while the caller computes: read `draw SECTIONS` and `finish` lines on stdin "
                         "(gaitflow paper; the store need not exist yet)")
    ap.add_argument("--timings", help="write NAME SECONDS lines here: start, reads, drawing, savefig, report")
    ap.add_argument("--started", type=float, help="CLOCK_MONOTONIC seconds at which the caller started this script")
    plot.add_format_options(ap, ("png", "svg"))  # what a browser shows inline
    args = ap.parse_args(argv)
    if plot.bad_dpi("report", args.dpi) or (not args.serve and plot.no_store("report", args.store)):
        return 2
    if not args.serve:
        f = open_checked(args.store)
        if f is None:
            return 2
        f.close()
    figdir = os.path.join(args.out, "figures")
    if not plot.make_dir("report", figdir):
        return 2
    store = os.path.abspath(args.store)
    plot.fonts_in_memory()  # PNG and SVG only
    if args.jobs > 1:
        plot.warm_up()  # inherited by the forked drawing processes
        import gc
        gc.freeze()  # the objects inherited stay out of the children's collections (no copy-on-write by them)
    drawer = Drawer(args.jobs)
    t_ready = time.monotonic()
    if args.serve:
        status = serve(args, store, figdir, drawer)
        if status is not None:
            drawer.abort()
            return status
    else:
        with h5py.File(store, "r") as f:
            drawer.submit(figure_tasks(f, store, figdir, args.format, args.dpi))
    t_finish = time.monotonic()
    if args.jobs > 1:  # the page's store reads while the drawing processes draw
        with h5py.File(store, "r") as f:
            store_reads(f)
    results = drawer.results()
    t_drawn = time.monotonic()
    for r in results:
        r["section"] = plot.FIGURE_BY_NAME[r["fn"]].section
    plot.write_manifest(os.path.join(figdir, "figures.json"), [e for r in results for e in r["manifest"]])
    doc = render(store, args.out, results, args.link)  # a list of strings
    path = os.path.join(args.out, "report.html")
    tmp = path + ".tmp.%d" % os.getpid()
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.writelines(doc)
    os.replace(tmp, path)
    if args.timings:
        t_end = time.monotonic()
        task_s = sum(r["seconds"] for r in results)
        reads = sum(r["reads"] for r in results)
        save = sum(r["savefig"] for r in results)
        write_timings(args.timings, {
            "start": t_ready - (args.started if args.started is not None else T_SCRIPT),
            "figures": sum(len(r["manifest"]) for r in results), "processes": max(1, args.jobs),
            "reads": reads, "drawing": task_s - reads - save, "savefig": save,
            "after_finish": t_drawn - t_finish, "report": t_end - t_drawn})
    failed = [r for r in results if r["error"]]
    for r in failed:
        print("report: figure %s%s failed:\n%s" % (r["fn"], " (%s)" % r["key"] if r["key"] else "", r["error"]),
              file=sys.stderr)
    if not args.quiet:
        for r in results:
            for n in r["notes"]:
                print("report: " + n)
        print(path)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
