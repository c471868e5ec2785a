"""CMU files -> the paper's Fig. 2 (cycles in the first PCA dimensions before and after
synchronisation) and a confusion matrix. Usage: python3 fig2_confusion.py [OUT_DIR] (data: $GAITFLOW_DATA)"""
import pathlib, sys
import numpy as np, matplotlib; matplotlib.use("Agg")
import matplotlib.pyplot as plt
import gaitflow

out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "."); out.mkdir(parents=True, exist_ok=True)
store = gaitflow.Store(out / "example.h5")
store.ingest(trials="02_01,02_02,07_01,07_02,07_03,35_01,35_02,35_03")  # or trials="paper": all 67
s = store.sync(b=6, mu=0.05, D=20, scope="all")["all"]
fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True, sharey="row")
for col, (title, X) in enumerate((("resampled", s.resampled), ("synchronised to the median", s.synchronized))):
    for row in range(2):
        axes[row, col].plot(X[:, :, row].T, lw=0.6, alpha=0.5)
        axes[row, col].plot(X[s.median, :, row], "k", lw=2, label=s.median_cycle["name"])
        axes[row, col].set(title="%s: PC%d (%d cycles)" % (title, row + 1, len(X)), xlabel="frame")
axes[0, 1].legend(loc="upper right", fontsize=7); fig.tight_layout(); fig.savefig(out / "fig2.png", dpi=120)
r = store.identify(b=6, mu=0.05, D=20, protocol="fullcycle")
fig, ax = plt.subplots(figsize=(4.5, 4))
ax.imshow(r.confusion, cmap="Blues", vmin=0, vmax=100)
for (i, j), v in np.ndenumerate(r.confusion.to_numpy()):
    ax.text(j, i, "%.0f%%\n(%d)" % (v, r.confusion_counts.iat[i, j]), ha="center", va="center", fontsize=8)
ax.set(xticks=range(len(r.confusion)), xticklabels=r.confusion.columns, yticks=range(len(r.confusion)),
       yticklabels=r.confusion.index, xlabel="predicted subject", ylabel="true subject",
       title="fullcycle: accuracy %.1f%%" % (100 * r.accuracy)); fig.tight_layout(); fig.savefig(out / "confusion.png", dpi=120)
print(r.confusion.round(1), "\naccuracy %.3f over %d tests" % (r.accuracy, len(r.tests)))
