"""Progress of long calls: a user callback, a tqdm bar when tqdm is installed, or nothing."""

try:  # optional: Debian's python3-tqdm
    import tqdm as _tqdm
except ImportError:  # pragma: no cover - depends on the machine
    _tqdm = None


class Progress:
    """One report: the stages now running, each a (name, done, total, unit) tuple."""

    __slots__ = ("stages",)

    def __init__(self, stages):
        self.stages = [tuple(s) for s in stages]

    @property
    def fraction(self):
        """done / total of the innermost (last) stage, or None when nothing is running."""
        if not self.stages or not self.stages[-1][2]:
            return None
        return self.stages[-1][1] / self.stages[-1][2]

    def __repr__(self):
        return "Progress(%r)" % (self.stages,)


def reporter(progress):
    """The callable the engine calls about every 0.1 s with a list of (name, done, total, unit).

    progress: None (a tqdm bar when tqdm is installed, else nothing), False (nothing), or a
    callable taking a :class:`Progress`. An exception it raises (KeyboardInterrupt included)
    stops the call and comes out of it; the store is left unchanged.
    Returns (callable or None, close function).
    """
    if progress is False or (progress is None and _tqdm is None):
        return None, lambda: None
    if callable(progress):
        return (lambda stages: progress(Progress(stages))), lambda: None
    if progress is not None and progress is not True:
        raise TypeError("progress: a callable, True, False or None")
    if _tqdm is None:
        return None, lambda: None
    bars = {}

    def report(stages):
        for name, done, total, unit in stages:
            bar = bars.get(name)
            if bar is None:
                bar = bars[name] = _tqdm.tqdm(total=total or None, desc=name, unit=" " + unit if unit else "it",
                                              leave=False)
            bar.n = done
            bar.refresh()

    def close():
        for bar in bars.values():
            bar.close()

    return report, close


def run(fn, progress, *args):
    """Calls fn(*args, reporter) with the reporter of `progress`, closing its bars afterwards."""
    report, close = reporter(progress)
    try:
        return fn(*args, report)
    finally:
        close()
