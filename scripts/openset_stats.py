#!/usr/bin/python3
"""Open-set statistics beyond `gaitflow openset`'s normalisations, from its --queries-csv.

    gaitflow openset --store paper.h5 --strangers DIRS... --queries-csv q.csv
    /usr/bin/python3 scripts/openset_stats.py q.csv

Every cycle query (genuine trial-disjoint, leave-one-subject-out, stranger) gets a score vector
over the enrolled subjects from each of:
  raw     the paper's log similarity against each subject's mean model (gaitflow's scores);
  lda     - the distance to each subject's class mean in the Maximum Margin Criterion projection
          (nodes/discriminant.*: class-balanced S_b - S_w, k = C - 1 dimensions), fitted on the
          query's training set;
  nn      - the distance to each subject's nearest training cycle (PCA metric).
The training set of a query is the enrolled cycles without the query's trial (genuine), without
its subject (leave-one-subject-out), or all of them (stranger): nothing of a query is in what
scores it. A trial's vector is the mean of its cycles' vectors (as gaitflow's sum fusion).
Statistics (higher = more genuine; the named subject is the best of the vector):
  best    the best entry;  ratio  the second-best distance over the best (lda, nn);
  cohort  the best minus the mean of the others;
  gshift  raw best minus the median of the named model's genuine scores (trial-disjoint, without
          the query's trial and subject): a per-model threshold learnt inside the training folds;
  fused   raw best / sd + w * (lda or nn entry of the named subject) / sd, w on a grid chosen by
          the EER of the other subjects' genuine and leave-one-subject-out queries (strangers
          never choose it), sd from those queries too.
Prints, per statistic and level: the EER against every impostor and against the leave-one-subject-
out ones alone (the training EER, whose crossing gives the threshold), the genuine queries named
right at that threshold, the impostors and strangers rejected, rank-1 accuracy.
"""
import collections
import csv
import sys

import numpy as np


def eer(genuine, impostor):
    """Equal error rate and threshold, as nodes/verification.cpp roc_curve."""
    g, im = np.sort(genuine), np.sort(impostor)
    values = np.unique(np.concatenate([g, im]))
    frr = [np.searchsorted(g, t, "left") / len(g) for t in values] + [1.0]
    far = [(len(im) - np.searchsorted(im, t, "left")) / len(im) for t in values] + [0.0]
    th = list(values) + [np.nextafter(values[-1], np.inf)]
    for i in range(len(th)):
        if far[i] > frr[i]:
            continue
        if i == 0:
            return (far[0] + frr[0]) / 2, th[0]
        a, b = far[i - 1] - frr[i - 1], far[i] - frr[i]
        return far[i - 1] + a / (a - b) * (far[i] - far[i - 1]), th[i]
    raise ValueError("no crossing")


def read(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    subjects = [int(c[6:]) for c in head if c.startswith("score_")]
    s0 = head.index("score_%02d" % subjects[0])
    x0 = head.index("x0")
    queries = []
    for r in rows[1:]:
        queries.append(dict(kind=r[0], id=r[1], trial=r[2], subject=int(r[3]),
                            raw=np.array([float(v) for v in r[s0:x0]]), x=np.array([float(v) for v in r[x0:]])))
    return subjects, queries


def mmc(X, y):
    """MMC projection (centre, W) of rows X labelled y, in the span of the centred rows."""
    centre = X.mean(0)
    _, sv, vt = np.linalg.svd(X - centre, full_matrices=False)
    basis = vt[: int((sv > 1e-9 * sv[0]).sum())].T
    Z = (X - centre) @ basis
    classes = np.unique(y)
    means = np.array([Z[y == c].mean(0) for c in classes])
    mu = means.mean(0)
    sb = sum(np.outer(m - mu, m - mu) for m in means) / len(classes)
    sw = sum((Z[y == c] - means[k]).T @ (Z[y == c] - means[k]) / (y == c).sum()
             for k, c in enumerate(classes)) / len(classes)
    ev, vec = np.linalg.eigh(sb - sw)
    order = np.argsort(ev)[::-1]
    k = min(len(classes) - 1, int((ev > 0).sum()))
    return centre, basis @ vec[:, order[:k]]


def add_vectors(subjects, queries):
    enrolled = [q for q in queries if q["kind"] == "loso"]  # every enrolled cycle, once
    X = np.array([q["x"] for q in enrolled])
    S = np.array([q["subject"] for q in enrolled])
    T = np.array([q["trial"] for q in enrolled])
    fits = {}
    for q in queries:
        key = {"genuine": ("trial", q["trial"]), "loso": ("subject", q["subject"])}.get(q["kind"], ("all",))
        if key not in fits:
            mask = T != q["trial"] if key[0] == "trial" else S != q["subject"] if key[0] == "subject" else T == T
            centre, W = mmc(X[mask], S[mask])
            fits[key] = (X[mask], S[mask], centre, W, (X[mask] - centre) @ W)
        Xt, St, centre, W, Y = fits[key]
        y = (q["x"] - centre) @ W
        lda, nn = [], []
        for s in subjects:
            m = St == s
            lda.append(-np.linalg.norm(y - Y[m].mean(0)) if m.any() else np.nan)
            nn.append(-np.linalg.norm(Xt[m] - q["x"], axis=1).min() if m.any() else np.nan)
        q["lda"], q["nn"] = np.array(lda), np.array(nn)


def trials(queries):
    groups = collections.OrderedDict()
    for q in queries:
        groups.setdefault((q["kind"], q["trial"]), []).append(q)
    out = []
    for (kind, trial), qs in groups.items():
        t = dict(kind=kind, id=trial, trial=trial, subject=qs[0]["subject"])
        for v in ("raw", "lda", "nn"):
            t[v] = np.mean([q[v] for q in qs], axis=0)
        out.append(t)
    return out


def best(v):
    return int(np.nanargmax(v)), np.nanmax(v)


def ratio(v):
    d = np.sort(-v[~np.isnan(v)])
    return d[1] / d[0] if d[0] > 0 else np.inf


def cohort(v):
    b, top = best(v)
    return top - np.nanmean(np.delete(v, b))


def evaluate(name, queries, subjects, stat, named):
    kinds = collections.defaultdict(list)
    right = []
    for q in queries:
        kinds[q["kind"]].append(stat(q))
        if q["kind"] == "genuine":
            right.append(subjects[named(q)] == q["subject"])
    g, l, x = (np.array(kinds[k]) for k in ("genuine", "loso", "stranger"))
    e_train, th = eer(g, l)
    # without strangers every impostor is a leave-one-subject-out one: the two EERs are one
    e_all = eer(g, np.concatenate([l, x]))[0] if len(x) else e_train
    named_ok = np.mean((g >= th) & np.array(right))
    strangers = f"{100 * np.mean(x < th):12.1f}%" if len(x) else f"{'-':>13s}"
    print(f"{name:22s} {100 * e_all:6.1f}% {100 * e_train:9.1f}% {100 * named_ok:8.1f}% {100 * np.mean(l < th):9.1f}%"
          f" {strangers} {100 * np.mean(right):8.1f}%")


def fused_stat(queries, subjects, other):
    """raw best / sd + w * other[named] / sd, w chosen leaving the query's subject out."""
    def parts(q):
        b, top = best(q["raw"])
        return top, q[other][b]
    train = [q for q in queries if q["kind"] in ("genuine", "loso")]
    grid = [0.0, 0.25, 0.5, 1.0, 2.0, 4.0]
    chosen = {}

    def fit(exclude):
        use = [q for q in train if q["subject"] != exclude]
        a = np.array([parts(q) for q in use])
        sd = a.std(0)
        genuine = np.array([q["kind"] == "genuine" for q in use])
        scores = [eer((a[genuine] / sd) @ [1, w], (a[~genuine] / sd) @ [1, w])[0] for w in grid]
        return sd, grid[int(np.argmin(scores))]
    for q in queries:
        key = q["subject"] if q["kind"] != "stranger" else None
        if key not in chosen:
            chosen[key] = fit(key)
    return lambda q: (np.array(parts(q)) / chosen[q["subject"] if q["kind"] != "stranger" else None][0]) @ \
        [1, chosen[q["subject"] if q["kind"] != "stranger" else None][1]]


def gshift_stat(queries, subjects):
    own = collections.defaultdict(list)  # model -> (trial, subject, genuine score)
    for q in queries:
        if q["kind"] == "genuine":
            own[q["subject"]].append((q["trial"], q["raw"][subjects.index(q["subject"])]))

    def stat(q):
        b, top = best(q["raw"])
        vals = [v for t, v in own.get(subjects[b], []) if t != q["trial"]]
        if len(vals) < 2:  # pooled over the models, without the query's subject
            vals = [v for s, lst in own.items() if s != q["subject"] for t, v in lst if t != q["trial"]]
        return top - np.median(vals)
    return stat


def main(path):
    subjects, cycles = read(path)
    add_vectors(subjects, cycles)
    for level, queries in (("cycle", cycles), ("trial", trials(cycles))):
        n = collections.Counter(q["kind"] for q in queries)
        print(f"\n{level} level: {n['genuine']} genuine, {n['loso']} leave-one-subject-out, {n['stranger']} stranger")
        print("statistic                 EER  EER(train)    named  LOSO unk  strangers unk   rank-1")
        by_raw = lambda q: best(q["raw"])[0]
        evaluate("raw best", queries, subjects, lambda q: best(q["raw"])[1], by_raw)
        evaluate("raw cohort", queries, subjects, lambda q: cohort(q["raw"]), by_raw)
        evaluate("raw gshift", queries, subjects, gshift_stat(queries, subjects), by_raw)
        for v in ("lda", "nn"):
            evaluate(f"{v} best", queries, subjects, lambda q, v=v: best(q[v])[1], lambda q, v=v: best(q[v])[0])
            evaluate(f"{v} ratio", queries, subjects, lambda q, v=v: ratio(q[v]), lambda q, v=v: best(q[v])[0])
            evaluate(f"raw + {v} fused", queries, subjects, fused_stat(queries, subjects, v), by_raw)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
