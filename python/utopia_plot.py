"""Plots and the results page of utopia's benchmark suites; reads only CSV and metrics files.

  python3 utopia_plot.py suite DIR --metric M
      DIR/results.csv (cells) and DIR/summary.csv (aggregates), each cell's metrics.jsonl:
      learning curves per group (one line per label: the mean over seeds, a band of one
      standard deviation), bars of the final IQM with its 95% bootstrap interval, as PNG
      and SVG under DIR/plots, and DIR/index.html with every table and plot.
  python3 utopia_plot.py runs --out OUT --metric M RUN_DIR...
      the curves of single runs in one figure, OUT/curves.png and OUT/curves.svg.

Needs matplotlib (Debian: python3-matplotlib); without it index.html holds the tables only
and the script exits with status 3.
"""

import argparse
import csv
import html
import json
import os
import re
import sys


def read_curve(run_dir, metric):
    """(env steps, value) of every metrics row that has the metric."""
    points = []
    path = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.exists(path):
        return points
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                row = json.loads(line)
            except ValueError:
                continue  # a row cut by a kill
            value = row.get(metric)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                points.append((int(row["env_steps"]), float(value)))
    return points


def value_at(curve, x):
    """The value of the last evaluation at or before env step x (curves are sorted)."""
    value = None
    for steps, v in curve:
        if steps > x:
            break
        value = v
    return value


def mean_and_std(curves):
    """Mean and standard deviation over seeds on the union of their evaluation steps,
    each seed holding its last evaluation (seeds evaluate at slightly different steps:
    evaluations fall on batch boundaries), from where every seed has one to where the
    first ends."""
    start = max(curve[0][0] for curve in curves)
    end = min(curve[-1][0] for curve in curves)
    xs = sorted({s for curve in curves for s, _ in curve if start <= s <= end})
    means, stds = [], []
    for x in xs:
        values = [value_at(curve, x) for curve in curves]
        m = sum(values) / len(values)
        var = sum((v - m) ** 2 for v in values) / (len(values) - 1) if len(values) > 1 else 0.0
        means.append(m)
        stds.append(var ** 0.5)
    return xs, means, stds


def slug(text):
    return re.sub(r"[^A-Za-z0-9_.=-]", "_", text) or "_"


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def save(fig, stem):
    fig.savefig(stem + ".png", dpi=110)
    fig.savefig(stem + ".svg")


def legend_label(label, dirs, cells):
    """The legend text, as "UTOPIA (3 seeds, 1 running)": the seeds whose curves are drawn,
    and how many of them are cells still under way (results.csv's finished column)."""
    running = sum(1 for d in set(dirs)
                  if any(c["dir"] == d and c["finished"] != "true" for c in cells))
    return "%s (%d seeds%s)" % (label, len(dirs), ", %d running" % running if running else "")


def plot_suite(directory, metric):
    cells = read_csv(os.path.join(directory, "results.csv"))
    summary = read_csv(os.path.join(directory, "summary.csv"))
    groups, labels = [], []
    for c in cells:
        if c["group"] not in groups:
            groups.append(c["group"])
        if c["label"] not in labels:
            labels.append(c["label"])
    figures = []
    problem = None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:
        problem = "matplotlib is not installed (%s)" % error
    if problem is None:
        out = os.path.join(directory, "plots")
        os.makedirs(out, exist_ok=True)
        for group in groups:
            fig, ax = plt.subplots(figsize=(6, 4))
            for label in labels:
                dirs = sorted({c["dir"] for c in cells if c["group"] == group
                               and c["label"] == label})
                curves = [(read_curve(os.path.join(directory, d), metric), d) for d in dirs]
                curves = [(c, d) for c, d in curves if c]
                if not curves:
                    continue
                xs, means, stds = mean_and_std([c for c, _ in curves])
                name = legend_label(label, [d for _, d in curves], cells)
                line, = ax.plot(xs, means, label=name)
                ax.fill_between(xs, [m - s for m, s in zip(means, stds)],
                                [m + s for m, s in zip(means, stds)],
                                color=line.get_color(), alpha=0.2, linewidth=0)
            ax.set_xlabel("env steps")
            ax.set_ylabel(metric)
            ax.set_title(group if group != "-"
                         else os.path.basename(os.path.abspath(directory)))
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            fig.tight_layout()
            stem = os.path.join(out, "curves_" + slug(group))
            save(fig, stem)
            plt.close(fig)
            figures.append(("learning curves: " + group, os.path.relpath(stem, directory)))
        final = [r for r in summary if r["budget"] == (summary[-1]["budget"] if summary else "")]
        if final:
            fig, ax = plt.subplots(figsize=(max(4, 1.2 * len(groups) * len(labels)), 4))
            width = 0.8 / max(1, len(labels))
            for i, label in enumerate(labels):
                rows = {r["group"]: r for r in final if r["label"] == label}
                xs, ys, lo, hi = [], [], [], []
                for g, group in enumerate(groups):
                    r = rows.get(group)
                    if r is None or r["iqm"] == "":
                        continue
                    iqm = float(r["iqm"])
                    xs.append(g + i * width)
                    ys.append(iqm)
                    lo.append(iqm - float(r["iqm_ci_low"]))
                    hi.append(float(r["iqm_ci_high"]) - iqm)
                ax.bar(xs, ys, width, yerr=[lo, hi], capsize=3, label=label)
            ax.set_xticks([g + 0.4 - width / 2 for g in range(len(groups))])
            ax.set_xticklabels(groups, fontsize=8)
            ax.set_ylabel("%s, IQM (95%% CI)" % metric)
            ax.set_title("at budget %s" % final[0]["budget"])
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3, axis="y")
            fig.tight_layout()
            stem = os.path.join(out, "final_bars")
            save(fig, stem)
            plt.close(fig)
            figures.append(("final values", os.path.relpath(stem, directory)))
    write_index(directory, metric, summary, figures, problem)
    if problem:
        sys.stderr.write("utopia_plot: %s; index.html holds the tables only\n" % problem)
        return 3
    return 0


def write_index(directory, metric, summary, figures, problem):
    e = html.escape
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>%s</title>"
             "<style>body{font-family:sans-serif;margin:2em;max-width:1100px}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
             "padding:3px 8px;font-size:14px}th{background:#eee}img{max-width:100%%}</style>"
             "</head><body>" % e(os.path.basename(directory.rstrip("/")))]
    parts.append("<h1>%s</h1><p>Metric <code>%s</code>. Tables: "
                 "<a href='results.md'>results.md</a>, <a href='summary.csv'>summary.csv</a>, "
                 "<a href='results.csv'>results.csv</a>.</p>"
                 % (e(os.path.basename(directory.rstrip("/"))), e(metric)))
    if problem:
        parts.append("<p><b>No plots:</b> %s.</p>" % e(problem))
    columns = ["label", "group", "budget", "n", "mean", "std", "iqm", "iqm_ci_low",
               "iqm_ci_high", "reached", "median_steps_to_threshold", "worst_after_threshold",
               "mean_wall_seconds", "mean_sps"]
    parts.append("<h2>Summary</h2><table><tr>%s</tr>" % "".join("<th>%s</th>" % e(c)
                                                            for c in columns))
    for r in summary:
        parts.append("<tr>%s</tr>" % "".join("<td>%s</td>" % e(r.get(c, "")) for c in columns))
    parts.append("</table>")
    for title, stem in figures:
        parts.append("<h2>%s</h2><img src='%s.png' alt='%s'> <a href='%s.svg'>SVG</a>"
                     % (e(title), e(stem), e(title), e(stem)))
    parts.append("</body></html>\n")
    path = os.path.join(directory, "index.html")
    with open(path + ".tmp", "w") as f:
        f.write("\n".join(parts))
    os.replace(path + ".tmp", path)


def plot_runs(out, metric, run_dirs):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:
        sys.stderr.write("utopia_plot: matplotlib is not installed (%s)\n" % error)
        return 3
    os.makedirs(out, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    for run_dir in run_dirs:
        curve = read_curve(run_dir, metric)
        if curve:
            ax.plot([s for s, _ in curve], [v for _, v in curve],
                    label=os.path.basename(os.path.normpath(run_dir)))
    ax.set_xlabel("env steps")
    ax.set_ylabel(metric)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, os.path.join(out, "curves"))
    print("wrote %s.png and %s.svg" % (os.path.join(out, "curves"), os.path.join(out, "curves")))
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="mode", required=True)
    s = sub.add_parser("suite")
    s.add_argument("directory")
    s.add_argument("--metric", default="eval/return_mean")
    r = sub.add_parser("runs")
    r.add_argument("--out", default="plots")
    r.add_argument("--metric", default="eval/return_mean")
    r.add_argument("run_dirs", nargs="+")
    args = parser.parse_args(argv)
    if args.mode == "suite":
        return plot_suite(args.directory, args.metric)
    return plot_runs(args.out, args.metric, args.run_dirs)


if __name__ == "__main__":
    sys.exit(main())
