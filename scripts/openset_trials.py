#!/usr/bin/python3
"""Trial-level open-set statistics from `gaitflow openset`'s exported scores (issue 17's open-set
target at the trial level; docs/method.md "Trial-level decisions").

    gaitflow openset --store paper.h5 --strangers DIRS... --queries-csv q.csv --windows-csv w.csv
    /usr/bin/python3 scripts/openset_trials.py q.csv w.csv [v.csv]

A trial's evidence is its cycles' full-cycle scores (q.csv) or every window of its cycles (w.csv),
each a vector over the enrolled models (NaN: outside the query's gallery). The named model is the
largest mean score; statistics (higher = more genuine):
  cycles: mean (gaitflow's `raw` trial), median, min, max of the cycles' scores against it;
  windows: mean (`win-mean`), median (`win-median`), 75th percentile of the windows' scores against
  it, and the mean over the windows of its score minus the best other model's (the margin).
Per statistic: the EER against every impostor and against the leave-one-subject-out ones (whose
crossing is the threshold, as gaitflow calibrates), the genuine trials named right and the
leave-one-subject-out trials rejected at it, the same with each subject's threshold calibrated
without that subject (nested), the strangers rejected, and an oracle bound: the most genuine
trials named at any threshold that rejects >= 95% of the strangers (chosen on the strangers, so
not a method: it shows what no threshold can exceed).
With a third table v.csv (`--windows-csv` of another run, e.g. `--covariance pca`): a trial named by
the vote of v.csv's windows, accepted on the mean of q.csv's cycle scores against that subject.
"""
import collections
import csv
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from openset_stats import eer  # noqa: E402  (the same EER as nodes/verification.cpp)


def read_groups(path):
    """(kind, trial, subject) -> list of score rows, and the subjects of the score columns."""
    groups = collections.OrderedDict()
    with open(path, newline="") as f:
        rows = csv.reader(f)
        head = next(rows)
        cols = [i for i, c in enumerate(head) if c.startswith("score_")]
        subjects = np.array([int(head[i][6:]) for i in cols])
        for r in rows:
            groups.setdefault((r[0], r[2], int(r[3])), []).append([float(r[i]) for i in cols])
    return subjects, {k: np.where(np.isnan(v := np.array(m)), -np.inf, v) for k, m in groups.items()}


def cycle_stats(M, key=None):
    w = int(np.argmax(M.mean(0)))
    c = M[:, w]
    return w, {"cycles mean": c.mean(), "cycles median": np.median(c), "cycles min": c.min(), "cycles max": c.max()}


def window_stats(M, key=None):
    w = int(np.argmax(M.mean(0)))
    c = M[:, w]
    other = np.delete(M, w, axis=1).max(1) if M.shape[1] > 1 else np.zeros(len(c))
    return w, {"windows mean": c.mean(), "windows median": np.median(c), "windows q75": np.quantile(c, 0.75),
               "windows margin": np.mean(c - other)}


def voted_stats(votes_of):
    """Named by the most windows of the same trial in another table; statistic: the cycles' mean."""
    def stats(M, key):
        V = votes_of[key]
        votes = np.where(np.isinf(V).all(0), -1, np.bincount(V.argmax(1), minlength=V.shape[1]))
        w = int(np.argmax(votes))
        return w, {"voted, mean": M.mean(0)[w]}
    return stats


def report(subjects, groups, stats):
    by = collections.defaultdict(lambda: collections.defaultdict(list))
    for key, M in groups.items():
        kind, _, subject = key
        w, values = stats(M, key)
        for name, v in values.items():
            by[name][kind].append((v, subjects[w] == subject, subject))
    for name, d in by.items():
        g = np.array([x[0] for x in d["genuine"]])
        ok = np.array([x[1] for x in d["genuine"]])
        gs = np.array([x[2] for x in d["genuine"]])
        im = np.array([x[0] for x in d["loso"]])
        ims = np.array([x[2] for x in d["loso"]])
        st = np.array([x[0] for x in d.get("stranger", [])])
        e_all = eer(g, np.concatenate([im, st]))[0]
        e_train, t = eer(g, im)
        named_n = rejected_n = 0
        for s in np.unique(np.concatenate([gs, ims])):
            ts = eer(g[gs != s], im[ims != s])[1]
            named_n += np.sum((g[gs == s] >= ts) & ok[gs == s])
            rejected_n += np.sum(im[ims == s] < ts)
        line = ("%-15s EER %5.1f%%  training %5.1f%%  named %5.1f%%  LOSO unknown %5.1f%%  nested: named %5.1f%% "
                "LOSO unknown %5.1f%%" % (name, 100 * e_all, 100 * e_train, 100 * np.mean((g >= t) & ok),
                                          100 * np.mean(im < t), 100 * named_n / len(g), 100 * rejected_n / len(im)))
        if len(st):
            oracle = max(np.mean((g >= u) & ok) for u in np.append(g, np.nextafter(st.max(), np.inf))
                         if np.mean(st < u) >= 0.95)
            line += "  strangers unknown %5.1f%%  oracle named %5.1f%%" % (100 * np.mean(st < t), 100 * oracle)
        print(line)


def main(queries_csv, windows_csv, votes_csv=None):
    subjects, groups = read_groups(queries_csv)
    print("trials: %d genuine, %d leave-one-subject-out, %d strangers" % tuple(
        sum(k[0] == kind for k in groups) for kind in ("genuine", "loso", "stranger")))
    report(subjects, groups, cycle_stats)
    report(*read_groups(windows_csv), window_stats)
    if votes_csv:
        vs, votes = read_groups(votes_csv)
        assert list(vs) == list(subjects), "the tables enrol different subjects"
        report(subjects, groups, voted_stats(votes))


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit("usage: openset_trials.py QUERIES.csv WINDOWS.csv [VOTES.csv] (gaitflow openset --queries-csv "
                 "--windows-csv)")
    main(*sys.argv[1:])
