"""plot.py - the charts of perf/RESULTS.md, made from the CSV files under
perf/results/ and nothing else.

    /usr/bin/python3 perf/plot.py [--results DIR] [--out DIR]
    /usr/bin/python3 perf/plot.py --check
    /usr/bin/python3 perf/plot.py --tables

Needs Debian's python3-matplotlib (the Makefile's PERF_PACKAGES; run it with
/usr/bin/python3, not a pyenv python3 first on the PATH).  Columns are read
by name.  Charts (PNG, into --out, default the results directory):

  speed_accuracy.png  study.csv: frame time (less file writing) against PSNR
                      versus brickwall-ref, one curve per method, one panel
                      per scene; ParaView's point (study_paraview.csv) on the
                      demo panel when that file exists
  brick_size.png      scale.csv and render.csv: frame time against brick
                      size (the thesis's Fig. 4.5)
  ranks.png           scale.csv: frame time against ranks (Fig. 4.6)
  resolution.png      scale.csv, render.csv, lod.csv, worst_case.csv: frame
                      time against megapixels (Fig. 4.7)
  traffic.png         scale.csv, coherence.csv: bytes fetched per rank
                      against ranks; bytes per frame of an orbit
  lod.png             lod.csv: frame time, bytes and PSNR against the LOD
                      error
  model.png           model.csv: measured frame time against the cost model
                      (equation 4.1 and the extended model)

--tables prints the Markdown tables of perf/RESULTS.md (study.csv,
model_rates.csv, model.csv, big.csv, big_ranks.csv) instead, so that they too come from the CSV.

A chart whose CSV is missing is skipped with a line saying so.  --check
builds every chart from the committed CSVs into a temporary directory and
fails (exit 1) when a CSV that a chart needs is missing, lacks a column, or
a chart cannot be drawn; it writes nothing under perf/results/.  Exit 2 on
a usage error.
"""
import argparse
import csv
import math
import os
import shutil
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
# The CSVs written before the scripts named the machine in a column were all
# measured on this one (README.md, "Accuracy and speed, measured").
DEFAULT_MACHINE = "the 2-vCPU development VM (PoCL 3.1 pthread-skylake-avx512)"


class ChartError(Exception):
    pass


def read_csv(results, name, need):
    """Rows of results/name as dicts; ChartError when the file or one of
    the columns in need is missing."""
    path = os.path.join(results, name)
    if not os.path.exists(path):
        raise ChartError("%s: missing" % path)
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ChartError("%s: no data rows" % path)
    missing = [c for c in need if c not in rows[0]]
    if missing:
        raise ChartError("%s: no column %s" % (path, ", ".join(missing)))
    return rows


def num(v):
    """float of a CSV cell; NaN for empty or non-numeric cells."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def machine_of(rows):
    m = rows[0].get("machine") if rows else None
    return m if m else DEFAULT_MACHINE


def finish(fig, out, name, machine):
    fig.text(0.01, 0.005, "machine: " + machine, fontsize=7, color="0.35")
    path = os.path.join(out, name)
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path


# ---- speed against accuracy -------------------------------------------------
METHODS = [  # method, label, style
    ("post", "post-classification, sampling", "o-"),
    ("pre", "pre-integrated, sampling", "s-"),
    ("ert", "early termination --ert", "^-"),
    ("lod", "LOD error T", "v-"),
    ("bricks", "device bricks", "D-"),
    ("jitter", "jitter (post, s=1)", "P-"),
    ("jitter-pre", "jitter (pre, s=1)", "X-"),
]
SCENE_TITLES = {"demo": "demo 256^3", "ml": "Marschner-Lobb 128^3",
                "mri": "MRI ch2better 301x370x316"}


def chart_speed_accuracy(plt, results, out):
    rows = read_csv(results, "study.csv",
                    ["scene", "method", "parameter", "frame_s", "render_s",
                     "psnr_vs_ref"])
    pv = []
    try:
        pv = read_csv(results, "study_paraview.csv",
                      ["tool", "frame_s_median", "psnr_vs_ref"])
    except ChartError:
        pass
    scenes = []
    for r in rows:
        if r["scene"] not in scenes:
            scenes.append(r["scene"])
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.2 * len(scenes), 4.8),
                             squeeze=False)
    for ax, sc in zip(axes[0], scenes):
        for method, label, style in METHODS:
            pts = [r for r in rows if r["scene"] == sc and r["method"] == method]
            pts = [(num(r["render_s"]), num(r["psnr_vs_ref"]), r["parameter"])
                   for r in pts]
            pts = [p for p in pts if p[0] > 0 and not math.isnan(p[1])]
            if not pts:
                continue
            if method in ("post", "pre"):
                pts.sort(key=lambda p: num(p[2]))
            line, = ax.plot([p[0] for p in pts], [p[1] for p in pts], style,
                            label=label, markersize=5, linewidth=1)
            for x, y, par in pts:
                ax.annotate(par, (x, y), fontsize=6, color=line.get_color(),
                            xytext=(3, 2), textcoords="offset points")
        if sc == "demo":
            # ParaView and brickwall's defaults timed in the same
            # interleaved runs (perf/paraview.sh; brickwall's time there
            # includes its PNG write, ParaView's is Render() alone)
            for r in pv:
                if r["tool"] == "paraview":
                    ax.plot([num(r["frame_s_median"])], [num(r["psnr_vs_ref"])],
                            "k*", markersize=11, label="ParaView 5.11 (Smart mapper)")
                elif r["tool"] == "brickwall":
                    ax.plot([num(r["frame_s_median"])], [num(r["psnr_vs_ref"])],
                            "k*", markersize=11, fillstyle="none",
                            label="brickwall default, same runs (with PNG write)")
        ax.set_xscale("log")
        ax.set_xlabel("frame time less file writing, s (median of 3 warm frames)")
        ax.set_ylabel("PSNR against brickwall-ref, dB")
        ax.set_title(SCENE_TITLES.get(sc, sc))
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle("Speed against accuracy, one %s tile" % px_of(rows))
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return [finish(fig, out, "speed_accuracy.png", machine_of(rows))]


def px_of(rows):
    return rows[0].get("image", "512x512") if rows else "512x512"


# ---- the thesis's figures from scale.csv ------------------------------------
def scale_rows(results):
    rows = read_csv(results, "scale.csv",
                    ["experiment", "store_brick", "wall", "megapixels", "ranks",
                     "frame_s", "per_rank_bytes_median"])
    return [r for r in rows if r["experiment"] == "traffic"]


def walls_of(rows):
    walls = []
    for r in rows:
        if r["wall"] not in walls:
            walls.append(r["wall"])
    return walls


def ints(rows, col):
    return sorted({int(num(r[col])) for r in rows})


def chart_brick_size(plt, results, out):
    rows = scale_rows(results)
    rend = read_csv(results, "render.csv",
                    ["volume", "image_px", "brick", "device_bricks", "kernel_s",
                     "frame_s"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    ax = axes[0]
    bricks = ints(rows, "store_brick")
    for w in walls_of(rows):
        for np_ in ints(rows, "ranks"):
            pts = sorted((int(num(r["store_brick"])), num(r["frame_s"])) for r in rows
                         if r["wall"] == w and int(num(r["ranks"])) == np_)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-",
                    label="%s, %d rank%s" % (w, np_, "s" if np_ > 1 else ""))
    ax.set_xscale("log", base=2)
    ax.set_xticks(bricks)
    ax.set_xticklabels([str(b) for b in bricks])
    ax.set_xlabel("brick edge, voxels (1024^3 16-bit gradient, cold frame)")
    ax.set_ylabel("frame time, s (slowest rank)")
    ax.set_title("Brick size, distributed (scale.csv)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    ax = axes[1]
    for vol in sorted({r["volume"] for r in rend}):
        for img in sorted({r["image_px"] for r in rend}):
            for mode in ("buffer", "image"):
                pts = sorted((int(num(r["brick"])), num(r["kernel_s"])) for r in rend
                             if r["volume"] == vol and r["image_px"] == img
                             and r["device_bricks"] == mode)
                if pts:
                    ax.plot([p[0] for p in pts], [p[1] for p in pts],
                            "o-" if mode == "buffer" else "s--",
                            label="demo %s, %s, %s" % (vol, img, mode))
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    rb = ints(rend, "brick")
    ax.set_xticks(rb)
    ax.set_xticklabels([str(b) for b in rb])
    ax.set_xlabel("brick edge, voxels (one rank, warm, ERT and skipping off)")
    ax.set_ylabel("kernel time, s")
    ax.set_title("Brick size, one rank (render.csv)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.suptitle("Frame time against brick size (thesis Fig. 4.5)")
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return [finish(fig, out, "brick_size.png", machine_of(rows))]


def chart_ranks(plt, results, out):
    rows = scale_rows(results)
    fig, ax = plt.subplots(figsize=(6.5, 4.6))
    ranks = ints(rows, "ranks")
    for w in walls_of(rows):
        for b in ints(rows, "store_brick"):
            pts = sorted((int(num(r["ranks"])), num(r["frame_s"])) for r in rows
                         if r["wall"] == w and int(num(r["store_brick"])) == b)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-",
                    label="%s (%s MP), brick %d" % (w, rows_mp(rows, w), b))
    ax.set_xscale("log", base=2)
    ax.set_xticks(ranks)
    ax.set_xticklabels([str(n) for n in ranks])
    ax.set_xlabel("ranks (2 vCPUs: beyond 2 ranks they share cores)")
    ax.set_ylabel("frame time, s (slowest rank, cold frame)")
    ax.set_title("Frame time against ranks (thesis Fig. 4.6), scale.csv")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return [finish(fig, out, "ranks.png", machine_of(rows))]


def rows_mp(rows, wall):
    for r in rows:
        if r["wall"] == wall:
            return r["megapixels"]
    return "?"


LOD_MP = {"1mp": 1024 * 1024 / 1e6, "2x2": 4 * 512 * 384 / 1e6,
          "lambdatable": 24.6, "lambdavision": 105.6}


def chart_resolution(plt, results, out):
    rows = scale_rows(results)
    rend = read_csv(results, "render.csv", ["volume", "image_px", "brick",
                                            "device_bricks", "frame_s"])
    fig, ax = plt.subplots(figsize=(6.8, 4.8))
    for np_ in ints(rows, "ranks"):
        for b in (64,):
            pts = sorted((num(r["megapixels"]), num(r["frame_s"])) for r in rows
                         if int(num(r["ranks"])) == np_ and int(num(r["store_brick"])) == b)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-",
                        label="gradient 1024^3, brick %d, %d rank%s (scale.csv)"
                        % (b, np_, "s" if np_ > 1 else ""))
    for vol in sorted({r["volume"] for r in rend}):
        pts = []
        for r in rend:
            if r["volume"] == vol and r["device_bricks"] == "buffer" and r["brick"] == "64":
                w, h = r["image_px"].split("x")
                pts.append((int(w) * int(h) / 1e6, num(r["frame_s"])))
        pts.sort()
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "s--",
                    label="demo %s, 1 rank, warm (render.csv)" % vol)
    try:
        lod = read_csv(results, "lod.csv", ["experiment", "wall", "ranks",
                                            "lod_error", "frame_s"])
        for T in ("0", "1"):
            pts = sorted((LOD_MP[r["wall"]], num(r["frame_s"]), r["ranks"]) for r in lod
                         if r["experiment"] == "lod" and r["lod_error"] == T
                         and r["wall"] in LOD_MP)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "^:",
                        label="gradient 1024^3, --lod-error %s, warm (lod.csv; "
                        "LambdaVision on 4 ranks)" % T)
    except ChartError as e:
        print("plot.py: resolution.png without lod.csv: %s" % e)
    try:
        wc = read_csv(results, "worst_case.csv", ["stage", "seconds_all_ranks"])
        for r in wc:
            if r["stage"] == "frame_slowest_rank":
                ax.plot([105.6], [num(r["seconds_all_ranks"])], "k*", markersize=10,
                        label="worst case: 1024^3 full resolution, 4 ranks (worst_case.csv)")
    except ChartError as e:
        print("plot.py: resolution.png without worst_case.csv: %s" % e)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("output megapixels")
    ax.set_ylabel("frame time, s")
    ax.set_title("Frame time against output resolution (thesis Fig. 4.7)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return [finish(fig, out, "resolution.png", machine_of(rows))]


def chart_traffic(plt, results, out):
    rows = scale_rows(results)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    ax = axes[0]
    ranks = ints(rows, "ranks")
    for w in walls_of(rows):
        for b in ints(rows, "store_brick"):
            pts = sorted((int(num(r["ranks"])), num(r["per_rank_bytes_median"]) / 1e6)
                         for r in rows if r["wall"] == w and int(num(r["store_brick"])) == b)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-",
                    label="%s, brick %d" % (w, b))
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xticks(ranks)
    ax.set_xticklabels([str(n) for n in ranks])
    ax.set_xlabel("ranks")
    ax.set_ylabel("MB fetched per rank (median over ranks, cold frame)")
    ax.set_title("Traffic against ranks (scale.csv)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    try:
        coh = read_csv(results, "coherence.csv", ["frame", "bytes"])
        ax.bar([int(num(r["frame"])) for r in coh], [num(r["bytes"]) / 1e6 for r in coh])
        ax.set_xlabel("frame of a 2-degree orbit (4 ranks, 4 MP)")
        ax.set_ylabel("MB fetched, all ranks")
        ax.set_title("Image coherence (coherence.csv)")
        ax.grid(True, alpha=0.3)
    except ChartError as e:
        ax.set_axis_off()
        print("plot.py: traffic.png without coherence.csv: %s" % e)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return [finish(fig, out, "traffic.png", machine_of(rows))]


def chart_lod(plt, results, out):
    rows = read_csv(results, "lod.csv", ["experiment", "wall", "ranks", "lod_error",
                                         "frame_s", "bytes_fetched", "psnr_vs_finest",
                                         "psnr_vs_ref"])
    rows = [r for r in rows if r["experiment"] == "lod"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4))
    for w in walls_of(rows):
        pts = sorted((num(r["lod_error"]), r) for r in rows if r["wall"] == w)
        lab = "%s, %s rank%s" % (w, pts[0][1]["ranks"], "s" if pts[0][1]["ranks"] != "1" else "")
        xs = [max(p[0], 0.25) for p in pts]   # T = 0 drawn at 0.25 on the log axis
        axes[0].plot(xs, [num(p[1]["frame_s"]) for p in pts], "o-", label=lab)
        axes[1].plot(xs, [num(p[1]["bytes_fetched"]) / 1e6 for p in pts], "o-", label=lab)
        ref = [(x, num(p[1]["psnr_vs_ref"])) for x, p in zip(xs, pts)]
        ref = [q for q in ref if not math.isnan(q[1])]
        if ref:
            axes[2].plot([q[0] for q in ref], [q[1] for q in ref], "o-",
                         label=lab + ", vs brickwall-ref")
        fin = [(x, num(p[1]["psnr_vs_finest"])) for x, p in zip(xs, pts)]
        fin = [q for q in fin if math.isfinite(q[1])]
        if fin:
            axes[2].plot([q[0] for q in fin], [q[1] for q in fin], "s--",
                         label=lab + ", vs T = 0")
    titles = ("warm frame time, s", "bytes fetched, cold frame, MB", "PSNR, dB")
    for ax, t in zip(axes, titles):
        ax.set_xscale("log", base=2)
        ax.set_xticks([0.25, 0.5, 1, 2, 4, 8])
        ax.set_xticklabels(["0", "0.5", "1", "2", "4", "8"])
        ax.set_xlabel("--lod-error T, pixels")
        ax.set_ylabel(t)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    axes[1].set_yscale("log")
    fig.suptitle("Level of detail, 1024^3 16-bit gradient (lod.csv)")
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return [finish(fig, out, "lod.png", machine_of(rows))]


def chart_model(plt, results, out):
    rows = read_csv(results, "model.csv", ["experiment", "ranks", "brick", "wall",
                                           "measured_s", "eq41_s", "extended_s"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    for ax, col, title in ((axes[0], "eq41_s", "equation 4.1 (worst case)"),
                           (axes[1], "extended_s", "extended model")):
        lo, hi = math.inf, 0
        for exp, style in (("worst", "o"), ("ordinary", "s")):
            for np_ in sorted({r["ranks"] for r in rows}):
                pts = [(num(r[col]), num(r["measured_s"])) for r in rows
                       if r["experiment"] == exp and r["ranks"] == np_]
                pts = [p for p in pts if p[0] > 0 and p[1] > 0]
                if not pts:
                    continue
                ax.plot([p[0] for p in pts], [p[1] for p in pts], style,
                        label="%s frame, %s rank%s" % (exp, np_, "s" if np_ != "1" else ""))
                lo = min([lo] + [min(p) for p in pts])
                hi = max([hi] + [max(p) for p in pts])
        if hi > 0:
            xs = [lo / 1.5, hi * 1.5]
            ax.plot(xs, xs, "k-", linewidth=0.8, label="measured = model")
            ax.fill_between(xs, [x * 0.75 for x in xs], [x * 1.25 for x in xs],
                            color="0.85", label="within 25%")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("model, s")
        ax.set_ylabel("measured frame time, s (slowest rank)")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle("The cost model against measurement (model.csv)")
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return [finish(fig, out, "model.png", machine_of(rows))]


def fmt(v, nd=3):
    x = num(v)
    if math.isnan(x):
        return v if v else "--"
    if abs(x) >= 100:
        return "%.0f" % x
    return ("%%.%dg" % nd) % x


def tables(results):
    """The Markdown tables of perf/RESULTS.md, from the CSVs."""
    rows = read_csv(results, "study.csv", ["scene", "method", "parameter", "frame_s",
                                           "render_s", "psnr_vs_ref", "max_abs"])
    print("### study.csv: render_s (s) / PSNR (dB) per setting\n")
    for sc in dict.fromkeys(r["scene"] for r in rows):
        print("%s:\n" % SCENE_TITLES.get(sc, sc))
        print("| method | setting: frame time less writing, s / PSNR, dB |")
        print("|---|---|")
        for method, label, _ in METHODS:
            pts = [r for r in rows if r["scene"] == sc and r["method"] == method]
            if pts:
                print("| %s | %s |" % (label, "; ".join(
                    "%s: %s / %s" % (r["parameter"], fmt(r["render_s"], 2),
                                     fmt(r["psnr_vs_ref"])) for r in pts)))
        print()
    try:
        rates = read_csv(results, "model_rates.csv", ["quantity", "brick", "bytes",
                                                       "seconds", "mb_s"])
        print("### model_rates.csv\n")
        print("| quantity | brick | bytes | seconds | MB/s (render: Ms/s) |")
        print("|---|---|---|---|---|")
        for r in rates:
            print("| %s | %s | %s | %s | %s |" % (r["quantity"], r["brick"], r["bytes"],
                                                 fmt(r["seconds"], 4), r["mb_s"] or "--"))
        print()
    except ChartError as e:
        print("(%s)" % e)
    try:
        mod = read_csv(results, "model.csv", ["experiment", "wall", "brick", "ranks",
                                              "measured_s", "eq41_s", "extended_s"])
        print("### model.csv: measured s, eq. 4.1 s (measured/model), extended s "
              "(measured/model)\n")
        print("| frame | wall | brick | ranks 1 | ranks 2 | ranks 4 |")
        print("|---|---|---|---|---|---|")
        keys = list(dict.fromkeys((r["experiment"], r["wall"], r["brick"]) for r in mod))
        for k in keys:
            cells = []
            for np_ in ("1", "2", "4"):
                m = [r for r in mod if (r["experiment"], r["wall"], r["brick"]) == k
                     and r["ranks"] == np_]
                if m:
                    r = m[0]
                    cells.append("%s; %s (%s); %s (%s)" % (
                        fmt(r["measured_s"]), fmt(r["eq41_s"]),
                        fmt(num(r["measured_s"]) / num(r["eq41_s"]), 2),
                        fmt(r["extended_s"]),
                        fmt(num(r["measured_s"]) / num(r["extended_s"]), 2)))
                else:
                    cells.append("--")
            print("| %s | %s | %s | %s |" % (k[0], k[1], k[2], " | ".join(cells)))
        print()
    except ChartError as e:
        print("(%s)" % e)

    try:
        big = read_csv(results, "big.csv", ["dims", "volume_bytes", "ram_bytes", "store_bytes",
                                            "prep_s", "prep_mb_s", "prep_cpu_s",
                                            "prep_peak_rss_mib", "dd_s", "dd_mb_s", "ratio",
                                            "first_frame_s", "last_frame_s",
                                            "first_fetched_bytes", "last_fetched_bytes",
                                            "max_peak_rss_mib", "voxels_equal", "images_equal",
                                            "load_before", "load_after"])
        print("### big.csv: larger than memory (perf/big.sh)\n")
        print("| volume | GiB / RAM GiB | store GB | prep s (MB/s; CPU s) | dd s (MB/s) | "
              "dd/prep | prep RSS MiB | frames s | fetched GB | rank RSS MiB | "
              "level check | load |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in big:
            print("| %s | %.0f / %.1f | %.1f | %s (%s; %s) | %s (%s) | %s | %s | %s, %s | "
                  "%.2f, %.2f | %s | voxels %s, images %s | %s-%s |" % (
                      r["dims"], num(r["volume_bytes"]) / 2**30, num(r["ram_bytes"]) / 2**30,
                      num(r["store_bytes"]) / 1e9, fmt(r["prep_s"]), fmt(r["prep_mb_s"]),
                      fmt(r["prep_cpu_s"]), fmt(r["dd_s"]), fmt(r["dd_mb_s"]), fmt(r["ratio"], 2),
                      fmt(r["prep_peak_rss_mib"]), fmt(r["first_frame_s"]),
                      fmt(r["last_frame_s"]), num(r["first_fetched_bytes"]) / 1e9,
                      num(r["last_fetched_bytes"]) / 1e9, fmt(r["max_peak_rss_mib"]),
                      "equal" if r["voxels_equal"] == "1" else "DIFFER",
                      "equal" if r["images_equal"] == "1" else "DIFFER",
                      r["load_before"], r["load_after"]))
        print()
        ranks = read_csv(results, "big_ranks.csv", ["frame", "rank", "frame_s", "disk_bytes",
                                                    "remote_bytes", "bricks_fetched",
                                                    "lod_coarsened", "peak_rss_mib"])
        print("### big_ranks.csv: per frame and rank\n")
        print("| frame | rank | frame s | disk MB | remote MB | bricks fetched | "
              "coarsened | peak RSS MiB |")
        print("|---|---|---|---|---|---|---|---|")
        for r in ranks:
            print("| %s | %s | %s | %.0f | %.0f | %s | %s | %s |" % (
                r["frame"], r["rank"], fmt(r["frame_s"]), num(r["disk_bytes"]) / 1e6,
                num(r["remote_bytes"]) / 1e6, r["bricks_fetched"], r["lod_coarsened"],
                fmt(r["peak_rss_mib"])))
        print()
    except ChartError as e:
        print("(%s)" % e)


CHARTS = [chart_speed_accuracy, chart_brick_size, chart_ranks, chart_resolution,
          chart_traffic, chart_lod, chart_model]


def main():
    ap = argparse.ArgumentParser(description="charts from perf/results/*.csv")
    ap.add_argument("--results", default=os.path.join(HERE, "results"))
    ap.add_argument("--out", default=None, help="where the PNGs go (default --results)")
    ap.add_argument("--check", action="store_true",
                    help="build every chart into a temporary directory; fail on any problem")
    ap.add_argument("--tables", action="store_true",
                    help="print the Markdown tables of perf/RESULTS.md and exit")
    a = ap.parse_args()
    if a.tables:
        try:
            tables(a.results)
        except ChartError as e:
            print("plot.py: %s" % e, file=sys.stderr)
            return 1
        return 0
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:
        print("plot.py: matplotlib missing (%s): apt-get install python3-matplotlib, "
              "run with /usr/bin/python3" % e, file=sys.stderr)
        return 1
    tmp = None
    if a.check:
        tmp = tempfile.mkdtemp(prefix="bw_plot_check_")
        out = tmp
    else:
        out = a.out or a.results
    os.makedirs(out, exist_ok=True)
    problems = 0
    try:
        for chart in CHARTS:
            try:
                for path in chart(plt, a.results, out):
                    size = os.path.getsize(path)
                    if size < 1000:
                        raise ChartError("%s: only %d bytes" % (path, size))
                    print("plot.py: %s (%d bytes)" % (path if not a.check else
                                                      os.path.basename(path), size))
            except ChartError as e:
                if a.check:
                    problems += 1
                    print("plot.py: FAIL %s: %s" % (chart.__name__, e))
                else:
                    print("plot.py: skipping %s: %s" % (chart.__name__, e))
    finally:
        if tmp:
            shutil.rmtree(tmp)
    if a.check:
        print("plot.py --check: %d charts, %d problems" % (len(CHARTS), problems))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
