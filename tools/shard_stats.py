"""Dataset statistics a user checks before training: numbers and one figure.

``compute(arrays, ...)`` takes the concatenated per-sample arrays of a dataset
(``global_rotation`` (N, 3) roll/pitch/yaw radians, ``keypoints_2d`` (N, K, 3),
``keypoints_2d_target`` (N, K, 2), ``camera`` (N, 3), ``betas`` (N, B), ``source_id``
(N,)) and returns a JSON-able summary; ``report`` prints it; ``figure`` draws the
histograms with matplotlib (Agg) into a PNG of exactly ``FIGSIZE * DPI`` pixels.
"""
import numpy as np

FIGSIZE = (16, 10)   # inches
DPI = 100            # -> 1600 x 1000 px


def _summary(x):
    x = np.asarray(x, np.float64).ravel()
    if x.size == 0:
        return {"mean": None, "std": None, "min": None, "max": None}
    return {"mean": float(x.mean()), "std": float(x.std()), "min": float(x.min()), "max": float(x.max()),
            "p1": float(np.percentile(x, 1)), "p99": float(np.percentile(x, 99))}


def compute(arrays, crop, keypoint_names, sources):
    """Summary dict (see module doc); ``sources`` the source table (names by source_id)."""
    out = {"num_samples": int(len(arrays["camera"])), "crop": int(crop)}
    rot = np.degrees(np.asarray(arrays["global_rotation"], np.float64))
    out["rotation_deg"] = {k: _summary(rot[:, i]) for i, k in enumerate(("roll", "pitch", "yaw"))}
    tgt = np.asarray(arrays["keypoints_2d_target"], np.float64)
    inside = (tgt >= 0).all(-1) & (tgt < crop).all(-1)
    out["target_x"], out["target_y"] = _summary(tgt[..., 0]), _summary(tgt[..., 1])
    out["target_inside_crop"] = float(inside.mean())
    out["camera_scale"] = _summary(arrays["camera"][:, 0])
    betas = np.asarray(arrays["betas"], np.float64)
    out["betas"] = [_summary(betas[:, i]) for i in range(betas.shape[1])]
    vis = np.asarray(arrays["keypoints_2d"])[..., 2] > 0
    out["input_visible"] = {str(n): float(v) for n, v in zip(keypoint_names, vis.mean(0))}
    out["target_inside_crop_per_keypoint"] = {str(n): float(v) for n, v in zip(keypoint_names, inside.mean(0))}
    ids = np.asarray(arrays["source_id"], np.int64)
    counts = np.bincount(ids, minlength=len(sources)) if len(ids) else np.zeros(len(sources), int)
    out["samples_per_source"] = {str(sources[i]) if i < len(sources) else f"#{i}": int(c)
                                 for i, c in enumerate(counts) if c > 0}
    out["num_sources_used"] = int((counts > 0).sum())
    return out


def _fmt(s):
    if s["mean"] is None:
        return "n/a"
    return (f"mean {s['mean']:9.3f}  std {s['std']:8.3f}  min {s['min']:9.3f}  max {s['max']:9.3f}  "
            f"p1 {s['p1']:9.3f}  p99 {s['p99']:9.3f}")


def report(stats, top_sources=20):
    """Human-readable lines of the summary."""
    lines = [f"samples: {stats['num_samples']}   crop: {stats['crop']} px   "
             f"sources used: {stats['num_sources_used']}"]
    for k, s in stats["rotation_deg"].items():
        lines.append(f"{k + ' (deg)':<22}{_fmt(s)}")
    lines.append(f"{'target x (px)':<22}{_fmt(stats['target_x'])}")
    lines.append(f"{'target y (px)':<22}{_fmt(stats['target_y'])}")
    lines.append(f"{'camera scale s':<22}{_fmt(stats['camera_scale'])}")
    lines.append(f"target keypoints inside the crop: {100 * stats['target_inside_crop']:.2f}%")
    for i, s in enumerate(stats["betas"]):
        lines.append(f"{f'beta {i}':<22}{_fmt(s)}")
    lines.append("per keypoint: input visible % / target inside crop %")
    for n, v in stats["input_visible"].items():
        lines.append(f"  {n:<18}{100 * v:7.2f}  {100 * stats['target_inside_crop_per_keypoint'][n]:7.2f}")
    items = sorted(stats["samples_per_source"].items(), key=lambda kv: -kv[1])
    lines.append(f"samples per source (top {min(top_sources, len(items))} of {len(items)}):")
    for name, c in items[:top_sources]:
        lines.append(f"  {c:8d}  {name}")
    return lines


def figure(arrays, stats, crop, keypoint_names, sources, path, title=None, top_sources=20):
    """Write the histograms to ``path`` (PNG, FIGSIZE * DPI pixels)."""
    from train.evaluation.figures import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=FIGSIZE, dpi=DPI)
    ax = axes[0, 0]
    rot = np.degrees(np.asarray(arrays["global_rotation"], np.float64))
    edges = np.linspace(min(-1.0, rot.min()), max(1.0, rot.max()), 49) if rot.size else 48
    for i, (k, c) in enumerate(zip(("roll", "pitch", "yaw"), ("C0", "C1", "C2"))):
        ax.hist(rot[:, i], bins=edges, histtype="step", lw=1.6, color=c, label=k)
    ax.set(title="global rotation (deg)", xlabel="degrees", ylabel="samples")
    ax.legend()

    ax = axes[0, 1]
    tgt = np.asarray(arrays["keypoints_2d_target"], np.float64).reshape(-1, 2)
    lim = (-0.25 * crop, 1.25 * crop)
    h = ax.hist2d(tgt[:, 0], tgt[:, 1], bins=60, range=[lim, lim], cmap="magma", cmin=1)
    ax.add_patch(plt.Rectangle((0, 0), crop, crop, fill=False, ec="C0", lw=1.5))
    ax.set(title=f"target keypoints in the crop ({100 * stats['target_inside_crop']:.1f}% inside)",
           xlabel="u (px)", ylabel="v (px)", aspect="equal")
    ax.invert_yaxis()
    fig.colorbar(h[3], ax=ax, label="keypoints")

    ax = axes[0, 2]
    ax.hist(np.asarray(arrays["camera"])[:, 0], bins=50, color="C4")
    ax.set(title="camera scale s (px per metre)", xlabel="s", ylabel="samples")

    ax = axes[1, 0]
    betas = np.asarray(arrays["betas"], np.float64)
    ax.boxplot([betas[:, i] for i in range(betas.shape[1])], whis=(1, 99), showfliers=False)
    ax.set(title="betas (box: quartiles, whiskers: 1-99%)", xlabel="component", ylabel="value")
    ax.set_xticks(range(1, betas.shape[1] + 1), [str(i) for i in range(betas.shape[1])])

    ax = axes[1, 1]
    names = list(stats["input_visible"])
    x = np.arange(len(names))
    ax.bar(x - 0.2, [100 * stats["input_visible"][n] for n in names], 0.4, label="input visible")
    ax.bar(x + 0.2, [100 * stats["target_inside_crop_per_keypoint"][n] for n in names], 0.4,
           label="target inside crop")
    ax.set_xticks(x, names, rotation=70, fontsize=7)
    ax.set(title="per-keypoint visibility (%)", ylim=(0, 125))
    ax.legend(loc="upper center", ncol=2, fontsize=8)

    ax = axes[1, 2]
    items = sorted(stats["samples_per_source"].items(), key=lambda kv: -kv[1])[:top_sources]
    labels = [n if len(n) <= 40 else "..." + n[-37:] for n, _ in items]
    ax.barh(np.arange(len(items)), [c for _, c in items], color="C2")
    ax.set_yticks(np.arange(len(items)), labels, fontsize=7)
    ax.invert_yaxis()
    ax.set(title=f"samples per source (top {len(items)} of {len(stats['samples_per_source'])})",
           xlabel="samples")

    fig.suptitle(title or f"{stats['num_samples']} samples", fontsize=12)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    save_figure(fig, path, dpi=DPI)
