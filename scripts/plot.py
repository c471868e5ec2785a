#!/usr/bin/python3
"""Figures of a gaitflow store: data set and cycle segmentation, PCA space, DSI synchronisation
(before/after, a synchronised pair and its disparity path, distances), action model, gait
analysis, identification (confusion matrices) and sweeps.

Usage: /usr/bin/python3 scripts/plot.py --store FILE.h5 --out DIR [--format png|svg|pdf] [--dpi N]

Run by `gaitflow plot`; scripts/report.py draws the same list (FIGURES, below) for its page. Needs
Debian's python3-matplotlib, python3-h5py and python3-numpy. Every figure whose data the store
lacks is skipped with a note; the path of every figure written is printed, and DIR/figures.json
lists each one's file, title, caption and store key. Exits 2 on a bad --dpi or when the store is
missing or unreadable, 1 when a figure failed to draw.

Titles carry readable parameters, never store keys (the key is a footnote); file names are
NAME[_TAG].FMT with TAG the non-default parameters. docs/figures.md describes every figure and
the naming rule.
"""
import argparse
import os
import re
import sys
import time
import traceback

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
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
    # Titles at the top of their panel (+ axes.titlepad) instead of placed above whatever the
    # panel's x axis has at its top: none of these figures has ticks there, and the placement
    # measures the axis of every panel of a row (about a tenth of a gait-events figure's time).
    "axes.titley": 1.0,
})


def _share_text_layout():
    """Text extents (and below, glyph bitmaps) once per process rather than once per figure:
    matplotlib caches a text's (width, height, descent) per renderer, and every figure saved gets
    a new renderer, so each figure measured its tick labels, titles and legend entries afresh
    (FreeType lays the glyphs out each time: about 0.1 ms per string, a tenth of the drawing;
    issue 20, docs/performance.md). For Agg the extents depend only on the text, the font
    properties and the dpi, so they are cached by those across figures; the pixels are the same."""
    import functools
    import matplotlib.text as mtext
    from matplotlib.backends.backend_agg import RendererAgg
    per_renderer = getattr(mtext, "_get_text_metrics_with_cache", None)
    measure = {}  # dpi -> a 1 x 1 renderer that only measures

    @functools.lru_cache(16384)
    def agg_metrics(text_, fontprop, ismath, dpi):
        if dpi not in measure:
            measure[dpi] = RendererAgg(1, 1, dpi)
        return measure[dpi].get_text_width_height_descent(text_, fontprop, ismath)

    def metrics(renderer, text_, fontprop, ismath, dpi):
        if type(renderer) is RendererAgg and ismath != "TeX":
            return agg_metrics(text_, fontprop.copy(), ismath, renderer.dpi)
        return per_renderer(renderer, text_, fontprop, ismath, dpi)
    if per_renderer is not None:  # matplotlib 3.6-3.9 (Debian 12: 3.6)
        mtext._get_text_metrics_with_cache = metrics

    # The glyph bitmap of a string, likewise: RendererAgg.draw_text lays the string out with
    # FreeType and rasterises it at angle 0 for every text drawn (the same tick labels in every
    # figure); the bitmap, its descent and offset depend only on the string, the font, the dpi,
    # the hinting and antialiasing, so they are kept and handed to the same draw_text_image call.
    from math import cos, radians, sin
    from matplotlib.backends.backend_agg import get_hinting_flag
    draw_text = RendererAgg.draw_text

    @functools.lru_cache(8192)
    def glyphs(renderer_dpi, text_, fontprop, flags, antialiased):
        if renderer_dpi not in measure:
            measure[renderer_dpi] = RendererAgg(1, 1, renderer_dpi)
        font = measure[renderer_dpi]._prepare_font(fontprop)
        font.set_text(text_, 0, flags=flags)
        font.draw_glyphs_to_bitmap(antialiased=antialiased)
        image = np.array(font.get_image())
        image.setflags(write=False)
        xo, yo = font.get_bitmap_offset()
        return image, font.get_descent() / 64.0, xo / 64.0, yo / 64.0

    def cached_draw_text(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
        if ismath or type(self) is not RendererAgg:
            return draw_text(self, gc, x, y, s, prop, angle, ismath, mtext)
        image, d, xo, yo = glyphs(self.dpi, s, prop.copy(), get_hinting_flag(),
                                  bool(matplotlib.rcParams["text.antialiased"]))
        xd, yd = d * sin(radians(angle)), d * cos(radians(angle))  # as RendererAgg.draw_text
        self._renderer.draw_text_image(image, round(x + xo + xd), round(y + yo + yd) + 1, angle, gc)
    version = tuple(int(v) for v in re.findall(r"\d+", matplotlib.__version__)[:2])
    if (3, 6) <= version < (3, 8):  # the draw_text above (3.8 takes the antialiasing per text)
        RendererAgg.draw_text = cached_draw_text

    # Mathtext ($\tilde{\psi}_1$, the model's symbols) likewise: every RendererAgg makes its own
    # MathTextParser, whose parse cache is keyed by the parser, so each figure parsed and
    # rasterised its formulas again (about 5 ms each). One parser per process, with a larger cache
    # (the raster it returns is only read: draw_text_image).
    from matplotlib.mathtext import MathTextParser
    shared_parser = MathTextParser("Agg")
    parse_once = functools.lru_cache(1024)(
        lambda s, dpi, prop: MathTextParser._parse_cached.__wrapped__(shared_parser, s, dpi, prop))

    class SharedMathText:
        @staticmethod
        def parse(s, dpi=72, prop=None):
            return parse_once(s, dpi, prop.copy() if prop is not None else None)
    agg_init = RendererAgg.__init__

    def init(self, *a, **k):
        agg_init(self, *a, **k)
        self.mathtext_parser = SharedMathText
    if (3, 6) <= version < (3, 8) and hasattr(MathTextParser._parse_cached, "__wrapped__"):
        RendererAgg.__init__ = init


_share_text_layout()


def write_png(fh, rgba, dpi):
    """An RGBA image (h x w x 4 uint8) as a PNG: filter type 0 (none) on every row, deflate level
    1, and the resolution (pHYs) as Pillow writes it. Pillow tries four filters per row and keeps
    the one with the smallest sum (libpng's heuristic): on plots (flat colours, thin lines) that
    costs more than the deflate itself and gives larger files; here the 53 figures of `gaitflow
    paper` encode in a third of the CPU time and about 5% smaller (docs/performance.md). The
    pixels are the same (an image decoder reads the same RGBA)."""
    import struct
    import zlib
    h, w, _ = rgba.shape
    rows = np.asarray(rgba, dtype=np.uint8).reshape(h, 4 * w)
    raw = np.zeros((min(h, 64), 4 * w + 1), np.uint8)  # 64 rows at a time, each after its filter byte
    z = zlib.compressobj(1)
    idat = []
    for y in range(0, h, len(raw)):
        n = min(len(raw), h - y)
        raw[:n, 1:] = rows[y:y + n]
        idat.append(z.compress(raw[:n]))
    idat.append(z.flush())

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(tag)))
    ppm = int(dpi / 0.0254 + 0.5)  # pixels per metre, as Pillow's dpi=
    fh.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)) +
             chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1)) + chunk(b"IDAT", b"".join(idat)) +
             chunk(b"IEND", b""))


def _fast_png():
    """savefig(..., format="png") through write_png for the Agg canvas when no metadata is asked
    for (SAVE_METADATA["png"] drops Pillow's Software entry) and no pil_kwargs: the rendering is
    matplotlib's own (FigureCanvasAgg.draw, under savefig's dpi and facecolor)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    import functools
    print_png = FigureCanvasAgg.print_png

    @functools.wraps(print_png)  # the same signature: savefig passes only what print_png takes
    def fast(self, filename_or_obj, *args, metadata=None, pil_kwargs=None):
        if args or pil_kwargs or any(v is not None for v in (metadata or {}).values()):
            return print_png(self, filename_or_obj, *args, metadata=metadata, pil_kwargs=pil_kwargs)
        FigureCanvasAgg.draw(self)
        rgba = np.asarray(self.buffer_rgba())
        if hasattr(filename_or_obj, "write"):
            return write_png(filename_or_obj, rgba, self.figure.dpi)
        with open(filename_or_obj, "wb") as fh:
            write_png(fh, rgba, self.figure.dpi)
    FigureCanvasAgg.print_png = fast


_fast_png()


def fonts_in_memory():
    """FreeType reads the font files from memory instead of through a Python file object:
    matplotlib's FT2Font loads every glyph of every string it lays out afresh (no glyph cache),
    and with a file each load is a seek and a read through Python (strace of one process drawing
    the paper's figures: 192,000 lseek and 80,000 read calls, about 25 µs per glyph). The same
    font bytes, so the same glyphs and pixels. For the Agg (PNG) and SVG figures only: the PDF
    backend embeds a font from its FT2Font's file name (plot.py --format pdf does not call this)."""
    import functools
    import io
    from matplotlib import font_manager, ft2font
    if getattr(font_manager, "_gaitflow_in_memory", False) or not hasattr(font_manager, "_get_font"):
        return

    @functools.lru_cache(16)
    def data(path):
        with open(path, "rb") as fh:
            return fh.read()

    @functools.lru_cache(64)
    def get_font(font_filepaths, hinting_factor, *, _kerning_factor, thread_id):  # font_manager._get_font's
        first, *rest = font_filepaths
        return ft2font.FT2Font(io.BytesIO(data(first)), hinting_factor, _kerning_factor=_kerning_factor,
                               _fallback_list=[ft2font.FT2Font(io.BytesIO(data(p)), hinting_factor,
                                                               _kerning_factor=_kerning_factor) for p in rest])
    font_manager._get_font = get_font
    font_manager._gaitflow_in_memory = True
    if hasattr(os, "register_at_fork"):  # as matplotlib's own cache: FT2Fonts are not shared across a fork
        os.register_at_fork(after_in_child=get_font.cache_clear)


def warm_up():
    """Draws and saves (to memory) one small figure with the kinds of text the figures have (tick
    labels, a title, mathtext, a legend): the fonts are loaded and the first-figure costs paid
    once, in report.py's parent before it forks its drawing processes, rather than once in each
    (about 45 ms of CPU per process; the parent does it while `gaitflow paper` ingests)."""
    import io
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 1], [0, 1], "o-", label="performance")
    ax.set_title("Warm-up")
    ax.set_ylabel(PSI % 1)
    ax.legend()
    fig.savefig(io.BytesIO(), format="png", dpi=DPI, metadata=SAVE_METADATA["png"])
    plt.close(fig)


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


_MEMO = {}


def memo(f, what, compute):
    """compute(), once per open store file and `what`: the file tags and the longest cycle are
    asked for by every figure (and per key), and each asking read every group of a collection.
    The file is told apart by its inode and mtime, so a store replaced by a commit (`gaitflow
    paper` draws while it runs) is read afresh."""
    try:
        st = os.fstat(f.id.get_vfd_handle())
        fid = (f.filename, st.st_ino, st.st_mtime_ns)
    except Exception:  # not a plain file driver: no memo
        return compute()
    k = (fid, what)
    if k not in _MEMO:
        _MEMO[k] = compute()
    return _MEMO[k]


FORMATS = ("png", "svg", "pdf")
DPI_RANGE = (20, 1200)
plt.rcParams["svg.hashsalt"] = "gaitflow"  # SVG ids from a fixed salt: the same store, the same file
SAVE_METADATA = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None}}
# The segmentation and gait-events figures (one per subject, 12 in wide, up to 23 bands) are saved
# at 9/11 of --dpi (90 at the default 110): 1080 pixels wide, their 7-9 pt text still legible, and
# about a sixth less of their drawing time (issue 20, docs/performance.md).
BIG_DPI_SCALE = 90 / 110
FOOTNOTE_IN = 0.24  # inches added below a figure for its footnote (the store key)


# ----------------------------------------------------------------------------------------------
# Readable parameters: titles and file names say what differs, store keys go in the footnote.

DEFAULTS = {"b": 10, "mu": 0.05, "D": 40, "boundary": "cyclic", "d": 10, "ends": "periodic",
            "covariance": "pca", "alpha": 1.0, "pca_scope": "global", "holdout": "cycle",
            "repeats": 10, "seed": 1, "excluded_subjects": "55"}


def num_text(v):
    """A parameter value as short text: 10, 0.05, 1e-07."""
    if isinstance(v, (bytes, np.bytes_)):
        return v.decode()
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return str(v)


def is_default(name, v, f=None):
    if name == "F":
        return f is not None and longest_cycle(f) == int(v)
    if name not in DEFAULTS:
        return False
    dv = DEFAULTS[name]
    try:
        return float(v) == float(dv) if not isinstance(dv, str) else str(v) == dv
    except (TypeError, ValueError):
        return False


def longest_cycle(f):
    """The default F: the longest training cycle, in frames (None without /cycles)."""
    def longest():
        if "cycles/start" not in f:
            return None
        a, z = f["cycles/start"][:], f["cycles/stop"][:]
        return int(np.max(z - a)) if len(a) else None
    return memo(f, "longest_cycle", longest)


SYNC_PARAMS = ("b", "mu", "D", "F", "boundary")
GREEK = {"mu": "μ", "alpha": "α"}


def sync_of(f, g):
    """The /sync group a model, analysis or identify group was made from (None when not stored)."""
    key = attr(g, "sync")
    if key and "sync" in f and str(key) in f["sync"]:
        return f["sync"][str(key)]
    return None


def params_of(f, g, names):
    """{name: value} of the attributes `names` found on g (sync parameters also from its /sync group)."""
    out = {}
    src = sync_of(f, g)
    for n in names:
        v = attr(g, n)
        if v is None and src is not None and n in SYNC_PARAMS:
            v = attr(src, n)
        if v is not None:
            out[n] = v
    return out


def tag_parts(f, params):
    """File-name parts of the parameters that differ from the CLI defaults: mu0.1, D20, clamp."""
    parts = []
    for n, v in params.items():
        if is_default(n, v, f):
            continue
        if n in ("boundary", "ends", "covariance", "protocol"):
            parts.append(num_text(v))
        elif n == "pca_scope":
            parts.append("pca-" + num_text(v))
        elif n == "holdout":
            parts.append("hold-" + num_text(v))
        elif n == "excluded_subjects":
            parts.append("x" + (num_text(v).replace(",", "-") or "none"))
        else:
            parts.append(n + num_text(v))
    return parts


def describe(f, params, skip_defaults=False):
    """Parameters as a readable line: b = 10, μ = 0.05, D = 40, F = 167, cyclic boundary."""
    out = []
    for n, v in params.items():
        if skip_defaults and is_default(n, v, f):
            continue
        if n == "boundary":
            out.append("%s boundary" % num_text(v))
        elif n == "ends":
            out.append("%s ends" % num_text(v))
        elif n == "covariance":
            out.append("covariance %s" % num_text(v))
        elif n == "pca_scope":
            out.append("%s PCA" % num_text(v))
        elif n == "holdout":
            out.append("held out: %s" % num_text(v))
        elif n == "excluded_subjects":
            out.append("excluding %s" % (num_text(v) or "none"))
        else:
            out.append("%s = %s" % (GREEK.get(n, n), num_text(v)))
    return ", ".join(out)


def sync_params(f, g):
    return params_of(f, g, SYNC_PARAMS)


def model_params(f, g):
    """Parameters of /models/<key> (the group, not its <name> subgroups)."""
    p = params_of(f, g, ("d", "ends"))
    if "ends" in p and p["ends"] == "splice" and attr(g, "window") is not None:
        p["window"] = attr(g, "window")
    first = next((g[n] for n in g if isinstance(g[n], h5py.Group)), None)
    src = sync_of(f, g) or (sync_of(f, first) if first is not None else None)
    sp = sync_params(f, src) if src is not None else {}
    return dict(sp, **p)


IDENTIFY_PARAMS = ("covariance", "alpha", "d", "pca_scope", "holdout", "repeats", "folds", "seed",
                   "excluded_subjects", "ends") + SYNC_PARAMS


def identify_params(f, g):
    p = params_of(f, g, IDENTIFY_PARAMS)
    proto = str(attr(g, "protocol", "?"))
    if proto not in ("subseq", "subseq-all"):
        p.pop("repeats", None)
    if proto not in ("subseq", "subseq-all", "kfold"):
        p.pop("seed", None)
    return p


def file_tags(f, collection, tag_of, same_kind=None, memo_as=None):
    """{key: file-name tag} of every group of /<collection>: `tag_of(key, group)` (parts joined by
    `_`); tags two keys share get `_k` + 6 hex digits of the key's SHA-1, so every name is unique
    and a key's name depends only on the store's keys, not on the order figures are drawn in."""
    if memo_as is not None:
        return memo(f, ("file_tags", collection, memo_as), lambda: file_tags(f, collection, tag_of, same_kind))
    import hashlib
    if collection not in f:
        return {}
    tags = {}
    for k in f[collection]:
        if same_kind is not None and not same_kind(f[collection][k]):
            continue
        try:
            tags[k] = "_".join(p for p in tag_of(k, f[collection][k]) if p)
        except Exception:  # an odd group still gets a name
            tags[k] = ""
    seen = {}
    for k, t in tags.items():
        seen.setdefault(t, []).append(k)
    return {k: (t + ("_" if t else "") + "k" + hashlib.sha1(k.encode()).hexdigest()[:6]) if len(seen[t]) > 1 else t
            for k, t in tags.items()}


def sync_tag(f, key):
    return file_tags(f, "sync", lambda k, g: tag_parts(f, sync_params(f, g)) +
                     ([] if attr(g, "scope", "all") == "all" else [str(attr(g, "scope"))])).get(key, "")


def model_tag(f, key):
    """Tags among the models of the same scope (whole action or per subject): they draw different figures."""
    scope = "all" in f["models"][key]
    return file_tags(f, "models", lambda k, g: tag_parts(f, model_params(f, g)),
                     lambda g: ("all" in g) == scope).get(key, "")


def cycle_spec_tag(spec):
    """02_01:0,05_01:0,07_02:0 -> 02_01c0-05_01c0-07_02c0 (more than 3 cycles: the first 3 and a count)."""
    cs = [c.strip().replace(":", "c") for c in str(spec).split(",") if c.strip()]
    return "-".join(cs) if len(cs) <= 3 else "-".join(cs[:3]) + "-and%d" % (len(cs) - 3)


def analysis_tag(f, key):
    def tag(k, g):
        m = attr(g, "model")
        mg = f["models"][str(m)] if m and "models" in f and str(m) in f["models"] else None
        return [cycle_spec_tag(attr(g, "cycles_spec", ""))] + (tag_parts(f, model_params(f, mg)) if mg is not None else [])
    return file_tags(f, "analysis", tag).get(key, "")


def identify_tag(f, key):
    return file_tags(f, "identify", lambda k, g: [str(attr(g, "protocol", "run"))] +
                     tag_parts(f, identify_params(f, g)), memo_as="identify").get(key, "")


def sweep_tag(f, key):
    def tag(k, g):
        grid = str(attr(g, "grid", ""))
        swept_names = [t.split("=")[0] for t in grid.split() if "=" in t]
        if not swept_names and isinstance(g, h5py.Group):  # no grid attribute: the columns that vary
            swept_names = list(swept(sweep_columns(g)[1], str(attr(g, "columns", "")).split(",")))
        return [str(attr(g, "protocol", "sweep"))] + ["-".join(swept_names) if swept_names else "grid"]
    return file_tags(f, "sweeps", tag).get(key, "")


class Out:
    """Writes figures as NAME[_TAG].FMT (TAG: the parameters that differ from the defaults, see
    docs/figures.md) and records each one's title and caption for the manifest (figures.json).
    A figure's store key is drawn as a footnote below it, never in a title."""

    def __init__(self, directory, fmt="png", dpi=DPI, quiet=False):
        self.dir = directory
        self.fmt = fmt
        self.dpi = dpi
        self.quiet = quiet
        self.used = set()
        self.written = []
        self.records = []  # (base, key, path)
        self.save_seconds = 0.0  # CPU seconds in savefig (render and encode), for the timings `gaitflow paper` prints
        self.shown = {}  # store key -> path of the figure showing it (several keys may share one)
        self.manifest = []

    def name(self, base, tag=""):
        n = base + ("_" + safe(tag) if tag else "")
        if n in self.used:  # cannot happen with file_tags; never overwrite a figure all the same
            i = 2
            while "%s_%d" % (n, i) in self.used:
                i += 1
            n = "%s_%d" % (n, i)
        self.used.add(n)
        return n + "." + self.fmt

    def save(self, fig, base, key=None, tag="", caption="", store_path=None, keys=None, dpi_scale=1.0, keep=False):
        """Saves `fig` as base[_tag].fmt; `caption` says what it shows (manifest), `store_path`
        (e.g. /sync/<key>) is drawn as the footnote; `keys`: every store key the figure shows
        (several runs sharing one confusion figure), `key` first. `dpi_scale`: the big figures drawn
        once per subject are saved at BIG_DPI_SCALE of --dpi (docs/figures.md). `keep`: a figure
        of kept_figure(), left open for the next key (its footnote is made at its first save and
        only its text changes after)."""
        foot = store_path or (key and ("key " + key)) or ""
        if keep and getattr(fig, "_gaitflow_footnote", None) is not None:
            fig._gaitflow_footnote.set_text("data: " + foot if foot else "")
        elif foot or keep:
            fig._gaitflow_footnote = add_footnote(fig, "data: " + foot if foot else "")
        path = os.path.join(self.dir, self.name(base, tag))
        t0 = time.process_time()
        dpi = max(DPI_RANGE[0], int(round(self.dpi * dpi_scale)))
        check = os.environ.get("GAITFLOW_CHECK_LAYOUT") and self.fmt == "png"
        if check:
            fig.set_dpi(dpi)  # savefig then keeps the dpi, and the extents checked are those drawn
        fig.savefig(path, dpi=dpi, format=self.fmt, metadata=SAVE_METADATA[self.fmt])  # PNG: write_png
        if check:
            problems = layout_problems(fig)
            line = "%s: %s\n" % (os.path.basename(path), "; ".join(problems) if problems else "ok")
            fd = os.open(os.environ["GAITFLOW_CHECK_LAYOUT"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                os.write(fd, line.encode())  # one write per figure: the drawing processes share the file
            finally:
                os.close(fd)
        titles = [t.get_text() for t in ([fig._suptitle] if fig._suptitle is not None else []) if t.get_text()]
        axes_titles = [a.get_title() for a in fig.axes if a.get_visible() and a.get_title()]
        if not keep:
            plt.close(fig)
        self.save_seconds += time.process_time() - t0
        self.written.append(path)
        keys = list(keys) if keys else ([key] if key else [])
        self.records.append((base, key, path))
        for k in keys:
            self.shown[k] = path
        self.manifest.append({"file": os.path.basename(path), "figure": base, "key": key or "",
                              "keys": keys, "title": (titles or axes_titles or [""])[0],
                              "axes_titles": axes_titles, "caption": caption, "footnote": foot})
        if not self.quiet:
            print(path)


def add_footnote(fig, text_):
    """Grows the figure by FOOTNOTE_IN at the bottom, moves everything up, writes `text_` there."""
    w, h = fig.get_size_inches()
    H = h + FOOTNOTE_IN
    k, d = h / H, FOOTNOTE_IN / H
    for ax in fig.axes:
        p = ax.get_position()
        ax.set_position([p.x0, p.y0 * k + d, p.width, p.height * k])
    for t in fig.texts + ([fig._suptitle] if fig._suptitle is not None else []):
        x, y = t.get_position()
        t.set_y(y * k + d)
    for lg in fig.legends:
        lg.set_bbox_to_anchor((0, d, 1, k), transform=fig.transFigure)
    fig.set_size_inches(w, H)
    return fig.text(0.006, 0.25 * d, text_, ha="left", va="bottom", fontsize=6.5, color="0.45")


_KEPT = {}  # (kind, shape) -> what make() returned: kept_figure()


def kept_figure(kind, shape, make):
    """make()'s figure (and the artists it returns with it) for figures of `kind` and `shape`,
    made once per process and drawn again for every key of that kind (the 17 confusion figures,
    the 12 gait-events figures): a new figure costs its Axes, and at its first draw every Tick
    (5 artists each) and text layout, about half of such a figure's time (issue 20,
    docs/performance.md). The caller sets every artist that depends on the key before each
    Out.save(..., keep=True); the figure tests check that such a figure is pixel for pixel the
    one drawn afresh (GAITFLOW_FRESH_FIGURES=1 draws every figure afresh)."""
    if os.environ.get("GAITFLOW_FRESH_FIGURES"):
        forget_kept()
    k = (kind, shape)
    if k not in _KEPT:
        _KEPT[k] = make()
    return _KEPT[k]


def forget_kept():
    """Closes the kept figures (after a figure failed: its state is not known)."""
    for v in _KEPT.values():
        plt.close(v[0] if isinstance(v, tuple) else v)
    _KEPT.clear()


def fixed_layout(fig, left, right, top, bottom, wspace=None, hspace=None):
    """Margins in inches (from the figure's edges to the axes' edges: tick labels, axis labels,
    titles, legends and the suptitle go there) and the gaps between axes (fractions of the mean
    axes width / height, as subplots_adjust takes them) instead of a tight_layout pass, which
    draws the figure once more only to measure its text (about 14% of the drawing time; issue 20,
    docs/performance.md). The margins were taken from tight_layout's on the paper's store, with a
    little more room; the figures' tests check that no text leaves the figure and that no two
    panels' labels overlap (check_layout)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h, bottom=bottom / h,
                        wspace=wspace, hspace=hspace)


def layout_problems(fig):
    """What a fixed layout got wrong, after the figure was drawn (savefig): text that leaves the
    figure, and labels of two panels, or a panel's and the figure's own text (suptitle, legends,
    footnote), that overlap. [] when none. Costs only the extents of text already laid out; run
    where GAITFLOW_CHECK_LAYOUT names a file (the figure tests), see Out.save."""
    from matplotlib.text import Text
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    tol = 1.5  # pixels
    out = []

    def outside(e):
        return e.x0 < -tol or e.y0 < -tol or e.x1 > W + tol or e.y1 > H + tol
    axes = [a for a in fig.axes if a.get_visible() and a.name != "3d"]
    boxes = [(a, a.get_tightbbox(r), a.get_position()) for a in axes]
    for a, ta, _ in boxes:  # the drawn tick labels, axis labels, titles and legends of a panel
        if outside(ta):
            out.append("panel %r: its labels leave the figure (%.0f..%.0f x %.0f..%.0f of %.0f x %.0f px)"
                       % (a.get_title()[:30], ta.x0, ta.x1, ta.y0, ta.y1, W, H))

    def overlap(a, b):
        return min(a.x1, b.x1) - max(a.x0, b.x0) > tol and min(a.y1, b.y1) - max(a.y0, b.y0) > tol
    for i, (a, ta, pa) in enumerate(boxes):
        for b, tb, pb in boxes[i + 1:]:
            if overlap(pa, pb):  # twins, insets and colorbars inside a panel: drawn over it on purpose
                continue
            if overlap(ta, tb):
                out.append("panels %r and %r overlap" % (a.get_title()[:30], b.get_title()[:30]))
    own = [t for t in fig.texts if t.get_visible() and t.get_text().strip()]
    own += [fig._suptitle] if fig._suptitle is not None and fig._suptitle.get_text() else []
    for t in own + list(fig.legends):
        e = t.get_window_extent(r)
        if outside(e):
            out.append("%r leaves the figure" % (t.get_text()[:30] if isinstance(t, Text) else "the legend"))
        for a, ta, _ in boxes:
            if overlap(e, ta):
                what = t.get_text()[:30] if isinstance(t, Text) else "the legend"
                out.append("%r overlaps panel %r" % (what, a.get_title()[:30]))
    return out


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
    fixed_layout(fig, 0.72, 0.16, 0.62, 0.6, wspace=0.16)
    out.save(fig, "pca_variance", caption="Explained variance ratio per principal component and cumulative; "
             "the dashed line marks the b used by the first synchronisation.", store_path="/pca")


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
                others = [i for i in range(N) if i != med]  # one collection: fast to draw
                ax.add_collection(LineCollection([np.column_stack([t, data[i, :, d]]) for i in others],
                                                 colors=[colors[subj[i]] for i in others], linewidths=0.6,
                                                 alpha=0.35))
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
                     "synchronisation to the median\n(%s; colour = subject)" % (N, nd, describe(f, sync_params(f, g))))
        fixed_layout(fig, 0.82, 0.26, 0.82, 1.4 if len(names) > 7 else 1.1, wspace=0.13, hspace=0.21)
        out.save(fig, "sync_before_after", key, sync_tag(f, key),
                 "The first PCA dimensions of every cycle over the normalised gait cycle, before and after "
                 "synchronisation to the median (black); colour = subject.", "/sync/" + key)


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
        ax.set_title("DSI distance matrix, %d cycles (%s)\nmedian within-subject %.1f, "
                     "between-subject %.1f" % (N, describe(f, sync_params(f, g)), w, bt))
        fixed_layout(fig, 0.3, 0.68, 0.52, 0.7)
        out.save(fig, "distance_matrix", key, sync_tag(f, key),
                 "Synchronisation distance D(n,m) of every ordered pair of cycles, grouped by subject.", "/sync/" + key)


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
                     "%s cycles; %s" % (attr(m, "n_cycles", "?"), describe(f, model_params(f, f["models"][key]))))
        fixed_layout(fig, 0.82, 0.26, 0.9, 0.6, wspace=0.27, hspace=0.36)
        out.save(fig, "model_mean_sigma", key, model_tag(f, key),
                 "Mean performance with ±1σ and ±3σ bands per PCA dimension.", "/models/%s/all" % key)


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
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)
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
        out.save(fig, "model_3d", key, model_tag(f, key),
                 "Mean performance in PC1-3 with direction vectors and the postures at six phases.",
                 "/models/%s/all" % key)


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
                     "%s" % describe(f, model_params(f, g)))
        fixed_layout(fig, 0.82, 2.35, 0.82, 0.6, wspace=0.23, hspace=0.16)
        out.save(fig, "subject_models", key, model_tag(f, key),
                 "Each subject's own mean performance against the action model.", "/models/" + key)


# ----------------------------------------------------------------------------------------------
# 5./6. Analysis


def analysis_model_text(f, g):
    m = str(attr(g, "model", ""))
    if "models" in f and m in f["models"]:
        return describe(f, model_params(f, f["models"][m]))
    return "not in this store"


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
                     "action model: %s" % (frame, P, analysis_model_text(f, g)))
        fixed_layout(fig, 1.0, 0.26, 0.82, 0.95, wspace=0.24, hspace=0.14)
        out.save(fig, "analysis_cosines", key, analysis_tag(f, key),
                 "Direction cosines of each analysed limb and axis over the synchronised cycle.", "/analysis/" + key)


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
        fig.suptitle("Gait analysis: differences between synchronised performances\naction model: %s"
                     % analysis_model_text(f, g))
        fixed_layout(fig, 0.64, 0.26, 0.82, 0.6, wspace=0.17, hspace=0.38)
        out.save(fig, "analysis_angles", key, analysis_tag(f, key),
                 "Angle between corresponding limbs per pair, and each performance's deviation from the model.",
                 "/analysis/" + key)


# ----------------------------------------------------------------------------------------------


# ----------------------------------------------------------------------------------------------
# Checks: cycle segmentation per trial, the disparity path of a pair, the synchronised pair


def cycle_name(f, row):
    """A /cycles row as people read it: 35_14 cycle 0 (frames 16–183)."""
    labels = cycle_labels(f)
    if not labels:
        return "row %d" % row
    t, _, k = labels[row]
    a, z = int(f["cycles/start"][row]), int(f["cycles/stop"][row])
    return "%s cycle %d (frames %d–%d)" % (t, k, a, z - 1)


def segmentation_keys(f):
    """Two-digit subjects with at least one trial holding the stored leg-angle signal."""
    if "trials" not in f:
        return []

    def keys():
        subs = {"%02d" % int(attr(f["trials"][t], "subject", int(t.split("_")[0]) if t[:2].isdigit() else 0))
                for t in f["trials"] if "leg_angle" in f["trials"][t]}
        return sorted(subs)
    return memo(f, "segmentation_keys", keys)


def segmentation_trials(f):
    """Two-digit subject -> its trials holding the leg-angle signal, in store order."""
    def trials():
        out = {}
        for t in f["trials"]:
            if "leg_angle" in f["trials"][t]:
                out.setdefault("%02d" % int(attr(f["trials"][t], "subject", 0)), []).append(t)
        return out
    return memo(f, "segmentation_trials", trials)


def cycle_spans(f):
    """(kept, discarded): per trial its kept cycles' (start, stop) and its discarded ones'
    (start, stop, reason), in /cycles order; read once per store file (every segmentation and
    gait-events figure asks)."""
    def spans():
        kept, disc = {}, {}
        if "cycles/trial" in f:
            for t, a, z in zip(f["cycles/trial"][:], f["cycles/start"][:], f["cycles/stop"][:]):
                kept.setdefault(text(t), []).append((int(a), int(z)))
        if "cycles/discarded/trial" in f:
            for t, a, z, why in zip(f["cycles/discarded/trial"][:], f["cycles/discarded/start"][:],
                                    f["cycles/discarded/stop"][:], f["cycles/discarded/reason"][:]):
                disc.setdefault(text(t), []).append((int(a), int(z), text(why)))
        return kept, disc
    return memo(f, "cycle_spans", spans)


MAXIMUM_STYLE = {  # kind -> (marker, colour, legend)
    "left behind": ("v", "tab:blue", "maximum, left leg behind (cycle boundary)"),
    "right behind": ("o", "tab:red", "maximum, right leg behind"),
    "too low": ("x", "0.45", "maximum rejected: too low"),
    "neither leg behind": ("x", "tab:orange", "maximum rejected: neither leg behind"),
}


def segmentation_canvas(n):
    """The figure of a segmentation figure of n trials (kept_figure): its size, axis labels,
    legend, suptitle position and layout."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    H = 1.3 * n + 1.6
    fig, ax = plt.subplots(figsize=(12, H))
    ax.grid(axis="y", visible=False)
    ax.set_ylabel("leg angle (°), one band per trial")
    ax.set_xlabel("frame")
    handles = [Line2D([], [], color="0.15", lw=1, label="smoothed angle between the legs")]
    handles += [Line2D([], [], marker=m, color=c, mfc=c if m != "o" else "none", ls="none", label=lab)
                for m, c, lab in MAXIMUM_STYLE.values()]
    handles += [Patch(color="tab:green", alpha=0.3, label="kept cycle"),
                Patch(color="0.82", label="discarded: incomplete at a trial's end"),
                Patch(color="tab:red", alpha=0.35, label="discarded: other reason (named)")]
    fig.legend(handles=handles, loc="lower center", ncol=4, frameon=False, fontsize=7.5)
    fig.suptitle("", y=1 - 0.12 / H, va="top")
    fixed_layout(fig, 0.6, 0.12, 0.55, 1.05)
    return fig, ax, []


def fig_segmentation(f, out, key=None):
    """Per subject: each trial's leg-angle signal with its maxima and the kept/discarded cycles.
    One figure per process and number of trials, its data drawn anew per subject (kept_figure)."""
    if "trials" not in f or not len(f["trials"]):
        return note("no /trials: segmentation figures skipped")
    keys = segmentation_keys(f)
    if not keys:
        return note("/trials/<t> hold no leg_angle (a store ingested before gaitflow stored it; "
                    "re-ingest to get it): segmentation figures skipped")
    kept, disc = cycle_spans(f)
    from matplotlib.collections import PolyCollection
    from matplotlib.ticker import MaxNLocator
    for sub in ([key] if key is not None else keys):
        trials = segmentation_trials(f).get(sub, [])
        if not trials:
            continue
        # One panel for the subject, one band per trial (top to bottom, the trials in store order)
        # with its own degree scale: a panel per trial cost about 70 ms of ticks and axes each
        # (docs/performance.md); the same signal, maxima, cycles and labels.
        sig = [np.degrees(np.asarray(f["trials"][t]["leg_angle"][:], dtype=float)) for t in trials]
        finite = np.concatenate([th[np.isfinite(th)] for th in sig] + [np.zeros(0)])
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        hi = hi if hi > lo else lo + 1.0
        lo, hi = lo - 0.04 * (hi - lo), hi + 0.04 * (hi - lo)
        span, n = hi - lo, len(trials)
        pitch = 1.45 * span  # a band and the line of its label
        fig, ax, drawn = kept_figure("segmentation", n, lambda: segmentation_canvas(n))
        for a in drawn:  # the previous subject's data
            a.remove()
        drawn.clear()
        base = {t: (n - 1 - k) * pitch - lo for k, t in enumerate(trials)}  # y of the band = angle + base
        label_y = ax.get_yaxis_transform()  # x in axes fractions, y in data
        lines, spans, marks = [], {"kept": [], "incomplete": [], "other": []}, {k: ([], []) for k in MAXIMUM_STYLE}
        ticks, tick_labels = [], []
        levels = [v for v in MaxNLocator(3).tick_values(lo, hi) if lo <= v <= hi]
        nk = nd = 0
        reasons = {}
        xmax = 1
        for t, th in zip(trials, sig):
            g = f["trials"][t]
            y0 = base[t]
            fps = float(attr(g, "fps", 120.0))
            xmax = max(xmax, len(th) - 1)
            box = (y0 + lo, y0 + hi)
            for a, z in kept.get(t, []):
                spans["kept"].append((a, z, box))
            for a, z, why in disc.get(t, []):
                r = short_reason(why)
                spans["incomplete" if r.startswith("incomplete cycle") else "other"].append((a, z, box))
                reasons[r] = reasons.get(r, 0) + 1
                if not r.startswith("incomplete cycle"):
                    drawn.append(ax.text(0.5 * (a + z), y0 + hi - 0.02 * span, r, ha="center", va="top", fontsize=7,
                                         color="darkred"))
            lines.append(np.column_stack([np.arange(len(th)), th + y0]))
            mx = np.asarray(g["maxima"][:], dtype=int) if "maxima" in g else np.zeros(0, int)
            kinds = [text(k) for k in g["maxima_kind"][:]] if "maxima_kind" in g else ["?"] * len(mx)
            for kind in MAXIMUM_STYLE:
                sel = np.array([k == kind for k in kinds], dtype=bool)
                if sel.any():
                    marks[kind][0].extend(mx[sel].tolist())
                    marks[kind][1].extend((th[mx[sel]] + y0).tolist())
            k1, d1 = len(kept.get(t, [])), len(disc.get(t, []))
            nk, nd = nk + k1, nd + d1
            ticks += [v + y0 for v in levels]
            tick_labels += ["%g" % v for v in levels]
            drawn.append(ax.text(0.0, y0 + hi + 0.06 * span, "%s: %d frames (%.1f s), %d cycle%s kept, %d discarded"
                                 % (t, len(th), len(th) / fps, k1, "" if k1 == 1 else "s", d1), transform=label_y,
                                 fontsize=9, ha="left", va="bottom"))
        styles = {"kept": ("tab:green", 0.13), "incomplete": ("0.82", 0.35), "other": ("tab:red", 0.25)}
        for what, rects in spans.items():
            if rects:
                c, alpha = styles[what]
                drawn.append(ax.add_collection(PolyCollection([[(a, y0), (z, y0), (z, y1), (a, y1)]
                                                               for a, z, (y0, y1) in rects],
                                                              facecolors=c, alpha=alpha, linewidths=0)))
        drawn.append(ax.add_collection(LineCollection(lines, colors="0.15", linewidths=1.0)))
        for kind, (m, c, _) in MAXIMUM_STYLE.items():
            if marks[kind][0]:
                drawn.extend(ax.plot(marks[kind][0], marks[kind][1], m, color=c, ms=6, mew=1.5, ls="none",
                                     mfc=c if m != "o" else "none"))
        ax.set_xlim(0, xmax)
        ax.set_ylim(-0.1 * span, (n - 1) * pitch + 1.3 * span)
        ax.set_yticks(ticks)
        ax.set_yticklabels(tick_labels, fontsize=8)
        fig._suptitle.set_text("Cycle segmentation, subject %s: %d trial%s, %d cycles kept, %d discarded"
                               % (sub, n, "" if n == 1 else "s", nk, nd))
        out.save(fig, "segmentation", sub, "S" + sub,
                 "Leg-angle signal used by cycle detection (method.md §3) per trial, with its candidate maxima "
                 "and the kept and discarded cycles.", "/trials/%s_*/leg_angle, /cycles" % sub,
                 dpi_scale=BIG_DPI_SCALE, keep=True)

def gait_event_keys(f):
    """The trials a gait-events figure is drawn for: the first trial (by name) of each subject
    that holds stored events (one per subject keeps the report's drawing time bounded)."""
    if "trials" not in f:
        return []

    def keys():
        first = {}
        for t in sorted(f["trials"]):
            if "events" in f["trials"][t] and "zeni" in f["trials"][t]["events"]:
                first.setdefault(t.split("_")[0], t)
        return sorted(first.values())
    return memo(f, "gait_event_keys", keys)


EVENT_STYLE = {"heel_strike": ("v", "heel strike"), "toe_off": ("^", "toe off")}
SIDE_COLOR = {"left": "tab:blue", "right": "tab:red"}


GAIT_PANELS = [("zeni", "position relative to the pelvis\nalong the direction of travel (m)",
                "Zeni et al. 2008: heel − pelvis (maxima: heel strike), toe − pelvis (minima: toe off)"),
               ("oconnor", "foot-centre vertical\nvelocity (m/s)",
                "O'Connor et al. 2007: foot-centre vertical velocity (heel strike: the minimum before the foot "
                "comes to rest; toe off: the maximum of the lift)")]


def gait_events_canvas(methods):
    """The figure of a gait-events figure whose trial has the event methods `methods`
    (kept_figure): its three panels with their labels, the cycle panel's rows, the legend."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    fig, axes = plt.subplots(3, 1, figsize=(12, 7.4), sharex=True, gridspec_kw={"height_ratios": [3, 3, 1.2]})
    for ax, (m, ylab, title) in zip(axes[:2], GAIT_PANELS):
        if m not in methods:
            ax.set_visible(False)
            continue
        ax.set_ylabel(ylab, fontsize=8)
        ax.set_title(title, fontsize=9, loc="left")
    ax = axes[2]
    ax.set_yticks([1, 0])
    ax.set_yticklabels(["Zeni HS", "O'Connor HS"], fontsize=8)
    ax.set_ylim(-0.6, 1.6)
    handles = [Line2D([], [], color="tab:blue", label="left"), Line2D([], [], color="tab:red", label="right"),
               Line2D([], [], color="0.3", ls="--", label="toe (Zeni)"),
               Line2D([], [], marker="v", color="0.3", ls="none", label="heel strike"),
               Line2D([], [], marker="^", color="0.3", ls="none", label="toe off"),
               Patch(color="tab:green", alpha=0.4, label="kept cycle")]
    fig.legend(handles=handles, loc="lower center", ncol=6, frameon=False, fontsize=8)
    fig.suptitle("")
    fig.subplots_adjust(left=0.09, right=0.99, top=0.92, bottom=0.12, hspace=0.35)
    return fig, axes, []


def fig_gait_events(f, out, key=None):
    """One trial: the Zeni and O'Connor signals with their events, and the kept/discarded cycles.
    One figure per process (and set of methods), its data drawn anew for each trial (kept_figure)."""
    keys = gait_event_keys(f)
    if not keys:
        return note("/trials/<t> hold no events (a store ingested before gaitflow detected gait events; "
                    "re-ingest to get them): gait-event figures skipped")
    for t in ([key] if key is not None else keys):
        g = f["trials"][t]
        ev = g["events"]
        fps = float(attr(g, "fps", 120.0))
        methods = tuple(m for m, _, _ in GAIT_PANELS if m in ev)
        fig, axes, drawn = kept_figure("gait_events", methods, lambda: gait_events_canvas(methods))
        for a in drawn:  # the previous trial's data
            a.remove()
        drawn.clear()
        for ax in axes:
            ax.relim()
        for ax, (m, _, _) in zip(axes[:2], GAIT_PANELS):
            if m not in ev:
                continue
            sig = np.asarray(ev[m]["signal"][:], dtype=float)
            x = np.arange(sig.shape[0])
            for s, side in enumerate(("left", "right")):
                c = SIDE_COLOR[side]
                drawn += ax.plot(x, sig[:, s], color=c, lw=1.0)
                if m == "zeni":
                    drawn += ax.plot(x, sig[:, 2 + s], color=c, lw=1.0, ls="--")
                for kind, (mk, _) in EVENT_STYLE.items():
                    name = "%s_%s" % (side, kind)
                    if name not in ev[m]:
                        continue
                    fr = np.asarray(ev[m][name][:], dtype=int)
                    col = s if kind == "heel_strike" or m != "zeni" else 2 + s
                    drawn += ax.plot(fr, sig[fr, col], mk, color=c, ms=6, ls="none")
            drawn.append(ax.axhline(0, color="0.6", lw=0.6))
        ax = axes[2]
        spans = cycle_spans(f)
        kept = spans[0].get(t, [])
        disc = [(a, z, short_reason(w)) for a, z, w in spans[1].get(t, [])]
        for a, z in kept:
            drawn.append(ax.axvspan(a, z, color="tab:green", alpha=0.25, lw=0))
        for a, z, why in disc:
            drawn.append(ax.axvspan(a, z, color="0.82" if why.startswith("incomplete") else "tab:red", alpha=0.35, lw=0))
        for row, m in enumerate(("zeni", "oconnor")):
            if m not in ev:
                continue
            for side in ("left", "right"):
                name = side + "_heel_strike"
                if name in ev[m]:
                    fr = np.asarray(ev[m][name][:], dtype=int)
                    drawn += ax.plot(fr, np.full(len(fr), 1 - row + (0.15 if side == "right" else -0.15)), "|",
                                     color=SIDE_COLOR[side], ms=9, mew=1.6)
        rule = text(attr(f["cycles"], "rule", "leg-angle")) if "cycles" in f else "leg-angle"
        ax.set_title("cycles (%s rule): kept green, discarded grey (incomplete) / red (other)" % rule,
                     fontsize=9, loc="left")
        ax.set_xlabel("frame (%g fps)" % fps)
        ax.set_xlim(0, max(int(attr(g, "frames", 1)) - 1, 1))
        fig._suptitle.set_text("Gait events, %s: %s" % (t, "heel strike and toe off per foot by two methods"))
        out.save(fig, "gait_events", t, t,
                 "Gait-event signals of trial %s by Zeni et al. 2008 and O'Connor et al. 2007, their heel strikes "
                 "and toe offs per foot, and the kept and discarded cycles (method.md, Gait events)." % t,
                 "/trials/%s/events" % t, dpi_scale=BIG_DPI_SCALE, keep=True)


def pair_of(g):
    """(median index, the other cycle's index) in a scope-all sync set: the cycle whose distance
    from the median is the median distance, a typical pair; None when fewer than 2 cycles."""
    if "median" not in g or "distance" not in g:
        return None
    med = int(g["median"][()])
    d = np.asarray(g["distance"][med], dtype=float)
    others = [i for i in range(len(d)) if i != med]
    if not others:
        return None
    o = sorted(others, key=lambda i: (d[i], i))
    return med, o[len(o) // 2]


def warped(p, delta, F, boundary):
    q = p + delta
    return np.mod(q, F) if boundary == "cyclic" else np.clip(q, 0, F - 1)


def sync_pair_groups(f):
    return [(k, g) for k, g in sync_groups(f, "all")
            if all(n in g for n in ("resampled", "synchronized", "disparity", "median", "distance"))]


def sync_pairs(f, name):
    """(key, group, median row, other row, cycle rows) of each scope-all sync with a pair to show;
    notes that figure `name` is skipped when the store has none."""
    groups = sync_pair_groups(f)
    if not groups:
        note("no /sync/<key>/disparity of scope all: %s.png skipped" % name)
    for key, g in groups:
        pr = pair_of(g)
        if pr is not None:
            yield key, g, pr[0], pr[1], g["cycles"][:]


def fig_disparity_path(f, out):
    for key, g, med, m, rows in sync_pairs(f, "disparity_path"):
        disp = np.asarray(g["disparity"][:], dtype=int)
        N, F = disp.shape
        D = int(attr(g, "D", 0))
        bnd = str(attr(g, "boundary", "cyclic"))
        X = g["resampled"]
        xn, xm = np.asarray(X[med], dtype=float), np.asarray(X[m], dtype=float)
        p = np.arange(F)
        fig, (ax, ay) = plt.subplots(1, 2, figsize=(12, 4.9), gridspec_kw={"width_ratios": [3, 2]})
        ax.add_collection(LineCollection([np.column_stack([p / F, disp[i]]) for i in range(N) if i not in (med, m)],
                                         colors="0.7", linewidths=0.5, alpha=0.35))
        ax.plot(p / F, disp[m], color="tab:red", lw=2, label="Δ(p) of the pair")
        ax.axhline(0, color="0.3", lw=0.8)
        for s_ in (-D, D):
            ax.axhline(s_, color="0.4", ls="--", lw=0.8)
        ax.plot([], [], color="0.7", lw=0.8, label="Δ(p) of every other cycle")
        ax.plot([], [], color="0.4", ls="--", lw=0.8, label="disparity range ±D = ±%d" % D)
        ax.set_xlim(0, 1)
        ax.set_xlabel("phase p/F of the median (pattern) cycle")
        ax.set_ylabel("disparity Δ(p) (resampled frames)")
        ax.set_title("Disparity path: frame p of the pattern matches frame p + Δ(p)", fontsize=9.5)
        ax.legend(loc="upper right", fontsize=7.5)
        C = ((xn[:, None, :] - xm[None, :, :]) ** 2).sum(axis=2)
        im = ay.imshow(C, origin="lower", cmap="magma_r", aspect="auto", interpolation="nearest",
                       extent=(-0.5, F - 0.5, -0.5, F - 0.5))
        q = warped(p, disp[m], F, bnd)
        ay.plot(q, p, ".", color="tab:cyan", ms=2.5, label="DSI path (p, p + Δ(p))")
        ay.plot([0, F - 1], [0, F - 1], color="0.35", ls=":", lw=1, label="no time shift")
        ay.set_xlabel("frame of the other cycle")
        ay.set_ylabel("frame p of the pattern")
        ay.set_title("Path over the frame-to-frame distance", fontsize=9.5)
        ay.grid(False)
        ay.legend(loc="upper left", fontsize=7)
        cb = fig.colorbar(im, ax=ay, fraction=0.046, pad=0.03)
        cb.set_label("squared distance in %d PCA dims" % xn.shape[1])
        fig.suptitle("Disparity path of %s against the median %s\n(%s; D(n,m) = %.2f)"
                     % (cycle_name(f, int(rows[m])), cycle_name(f, int(rows[med])),
                        describe(f, sync_params(f, g)), float(g["distance"][med, m])), fontsize=10.5)
        fixed_layout(fig, 0.74, 0.66, 0.8, 0.6, wspace=0.17)
        out.save(fig, "disparity_path", key, sync_tag(f, key),
                 "The disparity path Δ(p) of one typical cycle (the median distance from the pattern) against the "
                 "median cycle, among every cycle's path, and the same path over the frame-to-frame distance matrix.",
                 "/sync/%s/disparity" % key)


def fig_sync_pair(f, out):
    for key, g, med, m, rows in sync_pairs(f, "sync_pair"):
        R, S = g["resampled"], g["synchronized"]
        F, b = R.shape[1], R.shape[2]
        disp = np.asarray(g["disparity"][m], dtype=int)
        q = warped(np.arange(F), disp, F, str(attr(g, "boundary", "cyclic")))
        t = phase(F)
        nd = min(2, b)
        fig, axes = plt.subplots(nd, 2, figsize=(12, 2.9 * nd + 1.0), sharex=True, squeeze=False)
        for d in range(nd):
            for c, (data, what) in enumerate(((R, "before"), (S, "after"))):
                ax = axes[d, c]
                ax.plot(t, R[med, :, d], color="black", lw=2, label="median (pattern)")
                ax.plot(t, data[m, :, d], color="tab:red", lw=1.6, label="other cycle")
                if c == 0:
                    for i in range(0, F, max(1, F // 24)):
                        ax.plot([t[i], t[q[i]]], [R[med, i, d], R[m, q[i], d]], color="tab:cyan", lw=0.6, alpha=0.8)
                ax.set_xlim(0, 1)
                ax.set_title("PC%d %s synchronisation" % (d + 1, what), fontsize=9.5)
                if c == 0:
                    ax.set_ylabel(PSI % (d + 1))
        for ax in axes[-1]:
            ax.set_xlabel("phase p/F")
        axes[0, 0].plot([], [], color="tab:cyan", lw=0.8, label="matched frames p → p + Δ(p)")
        axes[0, 0].legend(loc="best", fontsize=7.5)
        fig.suptitle("Synchronised pair: %s onto the median %s\n(%s)"
                     % (cycle_name(f, int(rows[m])), cycle_name(f, int(rows[med])), describe(f, sync_params(f, g))),
                     fontsize=10.5)
        fixed_layout(fig, 0.82, 0.26, 0.8, 0.6, wspace=0.13, hspace=0.16)
        out.save(fig, "sync_pair", key, sync_tag(f, key),
                 "PC1 and PC2 of the pair of the disparity-path figure over phase, before and after warping the "
                 "other cycle onto the median by its disparity path.", "/sync/" + key)

# ----------------------------------------------------------------------------------------------
# Data set, identification and sweeps (also in the report)


RESULT_COLUMNS = ("accuracy", "mean_class_accuracy", "seconds", "tests")
LABEL_COLUMNS = ("identify_key",)  # a sweep row's /identify/<key>: a link, not a parameter


def pct(x, digits=1):
    try:
        return ("%." + str(digits) + "f%%") % (100.0 * float(x))
    except (TypeError, ValueError):
        return "–"


def num(v):
    """A number as a short string (ints without decimals, floats with up to 6 significant)."""
    if isinstance(v, (bytes, np.bytes_)):
        return v.decode()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return str(int(v)) if v.is_integer() and abs(v) < 1e15 else "%.6g" % v
    return str(v)


def scalar(ds):
    v = ds[()]
    return v.item() if hasattr(v, "item") else v


def short_reason(r):
    p = r.find(" (")
    return r[:p] if p >= 0 else r


def fig_dataset(f, out):
    """Cycles per subject: kept and discarded (stacked by reason)."""
    if "cycles/subject" not in f:
        return note("no /cycles: dataset_cycles.png skipped")
    subj = np.asarray(f["cycles/subject"][:], dtype=int)
    dtrial = [text(t) for t in f["cycles/discarded/trial"][:]] if "cycles/discarded/trial" in f else []
    dreason = [short_reason(text(r)) for r in f["cycles/discarded/reason"][:]] if dtrial else []
    tsub = {t: int(attr(f["trials"][t], "subject", int(t.split("_")[0]))) for t in f["trials"]} if "trials" in f else {}
    dsub = [tsub.get(t, int(t.split("_")[0])) for t in dtrial]
    subjects = sorted(set(subj.tolist()) | set(dsub))
    reasons = sorted(set(dreason))
    x = np.arange(len(subjects))
    fig, ax = plt.subplots(figsize=(12, 3.9))
    kept = np.array([np.sum(subj == s) for s in subjects])
    ax.bar(x - 0.2, kept, width=0.4, color="tab:green", label="kept cycles")
    bottom = np.zeros(len(subjects))
    cmap = plt.get_cmap("Set2")
    for i, r in enumerate(reasons):
        n = np.array([sum(1 for s2, r2 in zip(dsub, dreason) if s2 == s and r2 == r) for s in subjects])
        ax.bar(x + 0.2, n, width=0.4, bottom=bottom, color=cmap(i % 8), label="discarded: " + r)
        bottom += n
    for xi, k in zip(x, kept):
        ax.text(xi - 0.2, k + 0.4, str(k), ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x)
    ax.set_xticklabels(["S%02d" % s for s in subjects])
    ax.set_ylabel("walking cycles")
    ax.set_xlabel("subject")
    top = max(kept.max() if len(kept) else 1, bottom.max() if len(bottom) else 1)
    ax.set_ylim(0, top * 1.15 + 1)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Walking cycles per subject: %d kept, %d discarded" % (len(subj), len(dtrial)))
    fixed_layout(fig, 0.65, 0.15, 0.38, 0.6)
    out.save(fig, "dataset_cycles", caption="Kept cycles and discarded ones by reason, per subject.",
             store_path="/cycles")


def confusion_drawn(f, key):
    """What a confusion figure of /identify/<key> shows besides its title's parameters: the
    protocol, subjects, matrix, tests per true subject, accuracy and mean per-subject accuracy."""
    g = f["identify"][key]
    true = np.asarray(g["true"][:]) if "true" in g else None
    counts = np.unique(true, return_counts=True) if true is not None else None
    return (str(attr(g, "protocol", "?")), np.asarray(g["subjects"][:]), np.asarray(g["confusion"][:]), counts,
            scalar(g["accuracy"]) if "accuracy" in g else None,
            scalar(g["mean_class_accuracy"]) if "mean_class_accuracy" in g else None)


def same_drawn(a, b):
    """Exact equality (no tolerance) of two confusion_drawn() tuples; NaN equals NaN."""
    def eq(x, y):
        if x is None or y is None:
            return x is None and y is None
        if isinstance(x, tuple):
            return len(x) == len(y) and all(eq(u, v) for u, v in zip(x, y))
        if isinstance(x, np.ndarray):
            return x.shape == y.shape and x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f")
        return x == y or (x != x and y != y)
    return all(eq(x, y) for x, y in zip(a, b))


def confusion_groups(f):
    """/identify runs (with a confusion matrix) grouped by the figure they draw: runs whose
    protocol, subjects, stored confusion matrix, tests per subject, accuracy and mean per-subject
    accuracy are exactly equal (bitwise; e.g. `gaitflow paper`'s full-cycle runs at alpha 0, 1 and
    4) differ only in the parameters the title names, so they share one figure. Each group is a
    list of keys in store order, its figure's key (and file name) first: the member with the
    shortest file tag (the one nearest the defaults), the first of those in store order."""
    def groups():
        keys = [k for k in f["identify"] if "confusion" in f["identify"][k]] if "identify" in f else []
        out = []  # [(drawn, [keys])]
        for k in keys:
            d = confusion_drawn(f, k)
            for drawn, members in out:
                if same_drawn(drawn, d):
                    members.append(k)
                    break
            else:
                out.append((d, [k]))
        result = []
        for _, members in out:
            first = min(members, key=lambda k: (len(identify_tag(f, k)), members.index(k)))
            result.append([first] + [k for k in members if k != first])
        return result
    return memo(f, "confusion_groups", groups)


def run_extras(g):
    """ · PCA fold · holdout trial: the title's parameters of a run beyond covariance and α."""
    extra = [("PCA " + str(attr(g, "pca_scope"))) if attr(g, "pca_scope", "global") != "global" else "",
             ("holdout " + str(attr(g, "holdout"))) if attr(g, "holdout", "cycle") != "cycle" else ""]
    return "".join(" · " + e for e in extra if e)


def run_parameters(f, g):
    """The title's parameters of one run: cov pca · α = 1 (· PCA fold · holdout trial)."""
    return "cov %s · α = %s%s" % (attr(g, "covariance", "?"), num(attr(g, "alpha", "?")), run_extras(g))


def group_parameters(f, keys):
    """The title's parameters of the runs that share a figure: `cov action, pca · α = 0, 1, 4` when
    they are every combination of those values (and agree on the rest), else each run's, joined."""
    gs = [f["identify"][k] for k in keys]
    if len(gs) == 1:
        return run_parameters(f, gs[0])
    covs = sorted({str(attr(g, "covariance", "?")) for g in gs})
    alphas = sorted({float(attr(g, "alpha", float("nan"))) for g in gs})
    rest = {run_extras(g) for g in gs}
    combos = {(str(attr(g, "covariance", "?")), float(attr(g, "alpha", float("nan")))) for g in gs}
    if len(rest) == 1 and len(combos) == len(gs) == len(covs) * len(alphas):
        return "cov %s · α = %s%s" % (", ".join(covs), ", ".join(num(a) for a in alphas), rest.pop())
    return "; ".join(run_parameters(f, g) for g in gs)


def confusion_canvas(S, counts, fs):
    """The figure of a confusion heatmap of S subjects (kept_figure): the two images (the diagonal
    in blue, confusions in red), a text per cell (shown where fig_confusion writes one), the
    white lines between the cells, the ticks and the fixed layout."""
    side = 2.6 + 0.16 * S
    fig, ax = plt.subplots(figsize=(side + 0.9, side))
    zero = np.ma.masked_all((S, S))
    diag = ax.imshow(zero, cmap="Blues", vmin=-15, vmax=100, interpolation="nearest")
    off = ax.imshow(zero, cmap="Reds", vmin=-15, vmax=100, interpolation="nearest")
    cells = [[ax.text(j, i, "", ha="center", va="center", fontsize=fs, visible=False) for j in range(S)]
             for i in range(S)] if fs else []
    ax.set_xticks(range(S))
    ax.set_yticks(range(S))
    # White lines between the cells: one collection, not a minor tick per line (each tick is
    # made and drawn with its own lines and label).
    edges = np.arange(-0.5, S, 1)
    ax.add_collection(LineCollection([[(e, -0.5), (e, S - 0.5)] for e in edges] +
                                     [[(-0.5, e), (S - 0.5, e)] for e in edges], colors="white", linewidths=0.8))
    ax.grid(which="major", visible=False)
    ax.set_xlabel("predicted subject")
    ax.set_ylabel("true subject (tests)")
    fixed_layout(fig, 0.68 if counts else 0.52, 0.15, 0.52, 0.56 + (0.2 if S > 14 else 0))
    return fig, ax, diag, off, cells


def fig_confusion(f, out, key=None):
    """Confusion heatmap: the diagonal (correct) in blue, confusions in red; cells in percent. One
    figure per group of runs that draw the same (confusion_groups), `key` its first; one figure
    per process and shape, drawn again for each key (kept_figure)."""
    if key is None:
        return note("no /identify/<key> with a confusion matrix: confusion figures skipped")
    members = next((m for m in confusion_groups(f) if key in m), [key])
    g = f["identify"][key]
    C = np.asarray(g["confusion"][:], dtype=float)
    subjects = [int(s) for s in g["subjects"][:]]
    S = len(subjects)
    counts = {}
    if "true" in g:
        t, c = np.unique(np.asarray(g["true"][:]), return_counts=True)
        counts = dict(zip(t.tolist(), c.tolist()))
    fs = 8 if S <= 12 else (6.5 if S <= 20 else 0)
    fig, ax, diag, off, cells = kept_figure("confusion", (S, bool(counts)), lambda: confusion_canvas(S, bool(counts), fs))
    eye = np.eye(S, dtype=bool)
    diag.set_data(np.ma.masked_where(~eye, C))
    off.set_data(np.ma.masked_where(eye | (C <= 0), C))
    for i, row in enumerate(cells):
        for j, cell in enumerate(row):
            v = C[i, j]
            cell.set_visible(not (v < 0.05 and i != j))
            cell.set_text("%.0f" % v if v >= 9.95 or v == 0 else "%.1f" % v)
            cell.set_color("white" if v > 50 else "0.1")
    ax.set_xticklabels(["%02d" % s for s in subjects], rotation=90 if S > 14 else 0, fontsize=8)
    ax.set_yticklabels(["%02d (%d)" % (s, counts.get(s, 0)) if counts else "%02d" % s for s in subjects], fontsize=8)
    acc = scalar(g["accuracy"]) if "accuracy" in g else float("nan")
    mca = scalar(g["mean_class_accuracy"]) if "mean_class_accuracy" in g else float("nan")
    ax.set_title("%s · %s\naccuracy %s · per-subject %s"
                 % (attr(g, "protocol", "?"), group_parameters(f, members), pct(acc), pct(mca)), fontsize=9.5)
    same = (" The %d runs named in the title have exactly this matrix (and accuracy): one figure for them all."
            % len(members)) if len(members) > 1 else ""
    out.save(fig, "confusion", key, identify_tag(f, key),
             "Confusion matrix in percent of each true subject's tests; the diagonal is the per-subject accuracy."
             + same, "/identify/" + key + (" (+ %d more)" % (len(members) - 1) if len(members) > 1 else ""),
             keys=members, keep=True)


def sweep_columns(g):
    """(n, parameters {name: values}, results {name: values}) of a /sweeps/<key> group."""
    cols = {}
    for name in g:
        ds = g[name]
        if isinstance(ds, h5py.Dataset) and ds.ndim == 1:
            cols[name] = ds[:]
    lengths = {len(v) for v in cols.values()}
    n = max(lengths) if lengths else 0
    cols = {k: v for k, v in cols.items() if len(v) == n}
    params, results = {}, {}
    for k, v in cols.items():
        if v.dtype.kind in "OSU":
            v = np.array([text(x) for x in v], dtype=object)
        (results if k in RESULT_COLUMNS or k in LABEL_COLUMNS else params)[k] = v
    return n, params, results


def sweep_members(f):
    """{sweep key: [its rows' /identify keys]} for sweeps that name them."""
    out = {}
    for k in (f["sweeps"] if "sweeps" in f else []):
        g = f["sweeps"][k]
        if isinstance(g, h5py.Group) and "identify_key" in g:
            out[k] = [text(x) for x in g["identify_key"][:]]
    return out


def swept(params, order=None):
    """The parameters taking more than one value (label-like columns, all distinct strings, left out),
    in `order` (e.g. the sweep's `columns` attribute) where given."""
    out = {}
    names = [k for k in (order or []) if k in params] + sorted(k for k in params if k not in (order or []))
    for k in names:
        v = params[k]
        u = list(dict.fromkeys(v.tolist()))
        if len(u) < 2:
            continue
        if v.dtype == object and len(u) == len(v) and len(v) > 3:
            continue
        out[k] = v
    return out


def fig_sweep(f, out, key=None):
    if key is None:
        return note("no /sweeps: sweep figures skipped")
    g = f["sweeps"][key]
    n, params, results = sweep_columns(g)
    sw = swept(params, str(attr(g, "columns", "")).split(","))
    ys = [r for r in ("accuracy", "mean_class_accuracy") if r in results]
    if n == 0 or not sw or not ys:
        return note("/sweeps/%s has no swept parameter with accuracy: sweep figure skipped" % key)
    names = list(sw)
    ncol = min(3, len(names))
    nrow = int(np.ceil(len(names) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.3 * ncol + 0.6, 3.3 * nrow + 0.5), squeeze=False)
    errbars = False
    styles = {"accuracy": ("tab:blue", "o", "accuracy"),
              "mean_class_accuracy": ("tab:orange", "s", "mean per-subject accuracy")}
    for i, p in enumerate(names):
        ax = axes.flat[i]
        x = sw[p]
        numeric = x.dtype != object
        values = sorted(set(x.tolist())) if numeric else list(dict.fromkeys(x.tolist()))
        pos = {v: j for j, v in enumerate(values)}
        for r in ys:
            color, marker, label = styles[r]
            y = 100 * np.asarray(results[r], dtype=float)
            xs = np.asarray(x, dtype=float) if numeric else np.array([pos[v] for v in x], dtype=float)
            ax.scatter(xs, y, s=14, color=color, alpha=0.35, lw=0)
            if r == "accuracy" and "tests" in results:
                lo_, hi_ = wilson(np.asarray(results[r], dtype=float), np.asarray(results["tests"], dtype=float))
                ax.errorbar(xs, y, yerr=[y - 100 * lo_, 100 * hi_ - y], fmt="none", ecolor=color, alpha=0.35,
                            lw=0.8, capsize=2)
                errbars = True
            means = [np.nanmean(y[x == v]) for v in values]
            xm = np.asarray(values, dtype=float) if numeric else np.arange(len(values), dtype=float)
            ax.plot(xm, means, marker=marker, ms=4.5, lw=1.5, color=color,
                    label=label + (" (mean over the other parameters)" if len(names) > 1 else ""))
        if not numeric:
            ax.set_xticks(range(len(values)))
            ax.set_xticklabels([str(v) for v in values])
        elif len(values) > 2 and min(values) > 0 and max(values) / min(values) >= 50:
            ax.set_xscale("log")
        lo = min(np.nanmin(100 * np.asarray(results[r], dtype=float)) for r in ys)
        hi = max(np.nanmax(100 * np.asarray(results[r], dtype=float)) for r in ys)
        if errbars:
            lo_, hi_ = wilson(np.asarray(results["accuracy"], dtype=float), np.asarray(results["tests"], dtype=float))
            lo, hi = min(lo, 100 * np.nanmin(lo_)), max(hi, 100 * np.nanmax(hi_))
        pad = max(2.0, 0.08 * (hi - lo))
        ax.set_ylim(max(0.0, lo - pad), min(100.0, hi + pad) + (1.5 if hi + pad > 100 else 0))
        ax.set_xlabel(p)
        ax.set_ylabel("accuracy (%)")
        ax.set_title("accuracy against %s" % p)
        if i == 0:
            ax.legend(loc="best", fontsize=7)
    for j in range(len(names), nrow * ncol):
        axes.flat[j].set_visible(False)
    fixed = {p: v[0] for p, v in params.items() if p not in sw and len(v) and p in IDENTIFY_PARAMS}
    fig.suptitle("Sweep (%s) over %s: %d runs%s" % (attr(g, "protocol", "?"), ", ".join(GREEK.get(p, p) for p in names), n,
                                                  ("\nfixed: " + describe(f, fixed)) if fixed else ""))
    fig.tight_layout()
    caption = "Accuracy against each swept parameter: dots are single runs, lines the mean over the other parameters."
    if errbars:
        caption += (" Error bars: 95% Wilson score interval of each run's accuracy over its number of tests "
                    "(tests treated as independent, which subseq windows of one cycle are not).")
    out.save(fig, "sweep", key, sweep_tag(f, key), caption, "/sweeps/" + key)


def wilson(p, n, z=1.959964):
    """95% Wilson score interval (lo, hi) of proportions p over n trials (arrays); NaN where n = 0."""
    p, n = np.asarray(p, dtype=float), np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = p + z * z / (2 * n)
        h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        d = 1 + z * z / n
        return np.where(n > 0, (c - h) / d, np.nan), np.where(n > 0, (c + h) / d, np.nan)



class Figure:
    """One kind of figure: its function, report section, file name, what it shows, method.md section.
    `keys(f)` lists the groups it is drawn for one by one (report: one drawing task each)."""

    def __init__(self, fn, section, files, shows, method, keys=None):
        self.fn, self.section, self.files, self.shows, self.method, self.keys = fn, section, files, shows, method, keys

    @property
    def name(self):
        return self.fn.__name__


def identify_keys(f):
    """The keys confusion figures are drawn for: one per group of runs drawing the same."""
    return [m[0] for m in confusion_groups(f)]


def angles_keys(f):
    return [k for k in f["angles"] if isinstance(f["angles"][k], h5py.Group)] if "angles" in f else []


def angles_tag(f, key):
    def tag(k, g):
        sk = str(attr(g, "sync", ""))
        sg = f["sync"][sk] if "sync" in f and sk in f["sync"] else None
        return tag_parts(f, sync_params(f, sg)) if sg is not None else []
    return file_tags(f, "angles", tag).get(key, "")


def fig_joint_angles(f, out):
    keys = angles_keys(f)
    if not keys:
        return note("no /angles/<key>: joint_angles.png skipped (gaitflow angles --store S makes it)")
    for key in keys:
        g = f["angles"][key]
        mean, sd, subjects = g["mean"][:], g["sd"][:], [int(s) for s in g["subjects"][:]]
        n = g["n"][:] if "n" in g else np.ones(len(subjects))
        S, J, F = mean.shape
        rows = [("hip flexion", 0), ("knee flexion", 2)]
        if np.isfinite(mean[:, 4, :]).any():
            rows.append(("ankle dorsiflexion", 4))
        t = phase(F)
        colors = subject_colors(subjects)
        fig, axes = plt.subplots(len(rows), 2, figsize=(11, 2.6 * len(rows) + 1.2), sharex=True, squeeze=False)
        for r, (name, k0) in enumerate(rows):
            for side in range(2):
                ax = axes[r, side]
                k = k0 + side
                for i, s in enumerate(subjects):
                    m, d = mean[i, k], sd[i, k]
                    if not np.isfinite(m).any():
                        continue
                    ax.plot(t, m, lw=1.4, color=colors[s], label="%02d (%d)" % (s, n[i]))
                    ax.fill_between(t, m - d, m + d, color=colors[s], alpha=0.12, lw=0)
                ax.set_xlim(0, 1)
                if r == 0:
                    ax.set_title(("left" if side == 0 else "right") + " side")
                if side == 0:
                    ax.set_ylabel(name + " (deg)")
        for ax in axes[-1]:
            ax.set_xlabel("phase p/F (synchronised to the median cycle)")
        h, lab = axes[0, 0].get_legend_handles_labels()
        fig.legend(h, lab, loc="lower center", ncol=min(len(lab), 12), frameon=False, fontsize=8,
                   title="subject (cycles)", title_fontsize=8)
        sk = str(attr(g, "sync", ""))
        sg = f["sync"][sk] if "sync" in f and sk in f["sync"] else None
        fig.suptitle("Sagittal joint angles, mean ± 1 s.d. per subject over the synchronised cycle\n%s" %
                     (describe(f, sync_params(f, sg)) if sg is not None else sk))
        fixed_layout(fig, 0.74, 0.25, 0.82, 1.42, wspace=0.14, hspace=0.11)
        out.save(fig, "joint_angles", key, angles_tag(f, key),
                 "Hip and knee flexion (and ankle dorsiflexion where the trials have feet) per subject, "
                 "mean ± 1 s.d. of its cycles, over the phase of the median cycle.", "/angles/" + key)


def openset_keys(f):
    return [k for k in f["openset"] if isinstance(f["openset"][k], h5py.Group)] if "openset" in f else []


def fig_openset(f, out, key=None):
    """Open set (/openset/<key>, `gaitflow openset` or `train`): the genuine, leave-one-subject-out and
    stranger statistics of the default normalisation with its calibrated threshold; the DET curve of
    every normalisation; the CMC curve."""
    if key is None:
        return note("no /openset/<key> (run `gaitflow train` or `gaitflow openset`): open-set figure skipped")
    g = f["openset"][key]
    norm = text(attr(g, "default_norm", "raw"))
    level = "trial"
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    ax = axes[0]
    n = g[norm]
    parts = [("genuine_" + level, "genuine (trial-disjoint)", "tab:blue"),
             ("loso_" + level, "leave-one-subject-out", "tab:orange"),
             ("stranger_" + level, "strangers", "tab:red")]
    vals = [np.asarray(n[name][:], dtype=float) for name, _, _ in parts if name in n]
    lo, hi = (min(v.min() for v in vals), max(v.max() for v in vals)) if vals else (0, 1)
    bins = np.linspace(lo, hi, 31)
    for name, label, color in parts:
        if name in n:
            v = np.asarray(n[name][:], dtype=float)
            ax.hist(v, bins=bins, alpha=0.45, color=color, label="%s (%d)" % (label, len(v)))
    thr = float(attr(n, level + "_threshold", float("nan")))
    ax.axvline(thr, color="k", ls="--", lw=1, label="threshold %.4g (%s)" % (thr, text(attr(g, "calibration", "?"))))
    ax.set_xlabel("%s statistic of a trial (mean of its cycles' scores)" % norm)
    ax.set_ylabel("trials")
    ax.set_title("score distributions, %s" % norm)
    ax.legend(fontsize=7.5)
    ax = axes[1]
    for nm in [k for k in g if isinstance(g[k], h5py.Group)]:
        m = g[nm]
        if "roc_far_" + level not in m:
            continue
        far = np.asarray(m["roc_far_" + level][:], dtype=float)
        frr = np.asarray(m["roc_frr_" + level][:], dtype=float)
        eer = float(attr(m, level + "_eer", float("nan")))
        ax.plot(np.maximum(far, 1e-3), np.maximum(frr, 1e-3), lw=1.8 if nm == norm else 1.0,
                label="%s (EER %s)" % (nm, pct(eer)))
    ax.plot([1e-3, 1], [1e-3, 1], color="0.7", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(1e-3, 1)
    ax.set_ylim(1e-3, 1)
    ax.set_xlabel("false accept rate (impostor trials accepted)")
    ax.set_ylabel("false reject rate (genuine trials rejected)")
    ax.set_title("DET per normalisation (trials)")
    ax.legend(fontsize=7.5)
    ax = axes[2]
    if "cmc_cycle" in n:
        for lev, style in (("cycle", "-o"), ("trial", "-s")):
            c = np.asarray(n["cmc_" + lev][:], dtype=float)
            ax.plot(np.arange(1, len(c) + 1), 100 * c, style, label=lev + "s")
    ax.set_xlabel("rank")
    ax.set_ylabel("genuine queries with their subject within the rank (%)")
    ax.set_title("CMC (trial-disjoint, closed set)")
    ax.set_xticks(range(1, 6))
    ax.legend(fontsize=8)
    subjects = [int(s) for s in g["subjects"][:]]
    fig.suptitle("Open-set identification: %d enrolled subjects · α = %s · cov %s"
                 % (len(subjects), num(attr(g, "alpha", "?")), text(attr(g, "covariance", "?"))))
    fig.tight_layout()
    out.save(fig, "openset", key, "",
             "Open set: the decision statistic of genuine trial-disjoint queries, leave-one-subject-out impostors "
             "and strangers with the threshold calibrated on the training data alone (left); the DET curve of each "
             "score normalisation (middle); the CMC curve (right).", "/openset/" + key)


def sweep_keys(f):
    return [k for k in f["sweeps"] if isinstance(f["sweeps"][k], h5py.Group)] if "sweeps" in f else []


# The one list of figures: `gaitflow plot` draws them all, `gaitflow report` draws them all and
# places each in its section; docs/figures.md describes each (keep the three in step).
FIGURES = [
    Figure(fig_dataset, "data", "dataset_cycles", "kept and discarded cycles per subject", "§3"),
    Figure(fig_segmentation, "data", "segmentation_S<SS>", "per trial of subject SS: the leg-angle signal, "
           "its maxima and the kept/discarded cycles", "§3", segmentation_keys),
    Figure(fig_gait_events, "gait", "gait_events_<SS_TT>", "one trial per subject: the gait-event signals of both "
           "methods, their heel strikes and toe offs, the kept/discarded cycles", "Gait events", gait_event_keys),
    Figure(fig_pca_variance, "pca", "pca_variance", "explained variance per PC and cumulative", "§4"),
    Figure(fig_sync_before_after, "sync", "sync_before_after[_TAG]", "PC1-4 of every cycle before/after sync", "§5-§7"),
    Figure(fig_sync_pair, "sync", "sync_pair[_TAG]", "one typical cycle and the median before/after sync", "§6-§7"),
    Figure(fig_disparity_path, "sync", "disparity_path[_TAG]", "the disparity path Δ(p) of that pair", "§5-§6"),
    Figure(fig_distance_matrix, "sync", "distance_matrix[_TAG]", "N x N synchronisation distances", "§6-§7"),
    Figure(fig_model_mean_sigma, "model", "model_mean_sigma[_TAG]", "action model mean ± 1σ, 3σ", "§8"),
    Figure(fig_model_3d, "model", "model_3d[_TAG]", "model mean in PC1-3, directions, stick figures", "§8"),
    Figure(fig_subject_models, "model", "subject_models[_TAG]", "per-subject means against the action model", "§8"),
    Figure(fig_analysis_cosines, "analysis", "analysis_cosines[_TAG]", "limb direction cosines", "§9"),
    Figure(fig_analysis_angles, "analysis", "analysis_angles[_TAG]", "angles between limbs, deviation", "§9"),
    Figure(fig_joint_angles, "analysis", "joint_angles[_TAG]", "hip, knee (ankle) flexion per subject, mean ± s.d.",
           "§9"),
    Figure(fig_confusion, "identify", "confusion_<PROTOCOL>[_TAG]", "confusion heatmap of a run", "§10", identify_keys),
    Figure(fig_openset, "openset", "openset", "open set: score distributions, DET per normalisation, CMC",
           "Open set", openset_keys),
    Figure(fig_sweep, "sweeps", "sweep_<PROTOCOL>_<SWEPT>", "accuracy against each swept parameter", "§10",
           sweep_keys),
]
FIGURE_BY_NAME = {fg.name: fg for fg in FIGURES}


def draw(fg, f, out, key=None):
    """Draws figure kind `fg` into `out`: for `key` only, or for every key it has."""
    if fg.keys is None:
        return fg.fn(f, out)
    keys = [key] if key is not None else fg.keys(f)
    for k in keys or [None]:  # no keys: the function notes why it draws nothing
        fg.fn(f, out, k)


def write_manifest(path, entries):
    """figures.json: one object per figure (file, figure, key, title, axes_titles, caption, footnote)."""
    import json
    tmp = path + ".tmp.%d" % os.getpid()
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(entries, fh, indent=1, ensure_ascii=False)
        fh.write("\n")
    os.replace(tmp, path)


def add_format_options(ap, formats=FORMATS):
    ap.add_argument("--format", default="png", choices=formats, help="file format of the figures")
    ap.add_argument("--dpi", type=int, default=DPI, help="resolution, %d..%d (default %d)" % (DPI_RANGE + (DPI,)))


def bad_dpi(prog, dpi):
    """True, after saying why on stderr, when --dpi is out of range (the caller exits with 2)."""
    if DPI_RANGE[0] <= dpi <= DPI_RANGE[1]:
        return False
    print("%s: --dpi %d: must be %d..%d" % ((prog, dpi) + DPI_RANGE), file=sys.stderr)
    return True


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
    ap = store_parser("Draw the figures (PNG, SVG or PDF) of a gaitflow store; DIR/figures.json lists each "
                      "figure's file, title and caption.")
    ap.add_argument("--out", default="figures", help="output directory (created)")
    add_format_options(ap)
    args = ap.parse_args(argv)
    if bad_dpi("plot", args.dpi) or no_store("plot", args.store):
        return 2
    try:
        f = h5py.File(args.store, "r")
    except Exception as e:  # not HDF5, permissions, truncated...
        print("plot: %s: cannot read the store as HDF5 (%s)" % (args.store, e), file=sys.stderr)
        return 2
    if not make_dir("plot", args.out):
        f.close()
        return 2
    if args.format in ("png", "svg"):
        fonts_in_memory()
    out = Out(args.out, args.format, args.dpi)
    failed = []
    with f:
        for fg in FIGURES:
            try:
                draw(fg, f, out)
            except Exception:
                forget_kept()
                plt.close("all")
                failed.append(fg.name)
                print("plot: %s failed:\n%s" % (fg.name, traceback.format_exc()), file=sys.stderr)
    write_manifest(os.path.join(args.out, "figures.json"), out.manifest)
    if failed:
        print("plot: %d figure(s) failed: %s" % (len(failed), ", ".join(failed)), file=sys.stderr)
        return 1
    if not out.written:
        note("the store holds nothing to plot")
    return 0


if __name__ == "__main__":
    sys.exit(main())
