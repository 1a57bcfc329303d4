"""python/utopia_plot.py on a fixed suite directory: valid PNG and SVG files and an
index.html holding the summary table and the plots."""

import csv
import io
import json
import os
import sys
import tempfile
import unittest
import xml.etree.ElementTree as ElementTree

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "python"))

import utopia_plot  # noqa: E402

try:
    import matplotlib  # noqa: F401

    HAVE_MATPLOTLIB = True
except ImportError:
    HAVE_MATPLOTLIB = False

RESULTS = """cell,label,group,seed,budget,env_steps,value,steps_to_threshold,worst_after_threshold,wall_seconds,sps,finished,dir
A/seed1,A,map=3m,1,final,300,0.5,200,0.5,1.0,300,true,runs/A/map=3m/seed1
A/seed2,A,map=3m,2,final,302,0.7,100,0.6,1.0,302,true,runs/A/map=3m/seed2
"""
SUMMARY = """label,group,budget,n,mean,std,iqm,iqm_ci_low,iqm_ci_high,reached,median_steps_to_threshold,worst_after_threshold,mean_wall_seconds,mean_sps
A,map=3m,final,2,0.6,0.141421,0.6,0.5,0.7,2/2,150,0.5,1.0,301
"""
CURVES = {"runs/A/map=3m/seed1": [(100, 0.1), (200, 0.4), (300, 0.5)],
          "runs/A/map=3m/seed2": [(102, 0.3), (201, 0.6), (302, 0.7)]}


class PlotTest(unittest.TestCase):
    def make_suite(self, root):
        for name, text in (("results.csv", RESULTS), ("summary.csv", SUMMARY)):
            with open(os.path.join(root, name), "w") as f:
                f.write(text)
        for run, points in CURVES.items():
            os.makedirs(os.path.join(root, run))
            with open(os.path.join(root, run, "metrics.jsonl"), "w") as f:
                for steps, value in points:
                    f.write(json.dumps({"env_steps": steps, "eval/win_rate": value}) + "\n")
                f.write(json.dumps({"env_steps": 303, "eval/win_rate": None}) + "\n")

    def test_mean_and_std_hold_each_seed_s_last_evaluation(self):
        xs, means, stds = utopia_plot.mean_and_std(list(CURVES.values()))
        # From 102 (both seeds have evaluated) to 300 (the first seed's end).
        self.assertEqual(xs, [102, 200, 201, 300])
        self.assertAlmostEqual(means[0], (0.1 + 0.3) / 2)
        self.assertAlmostEqual(means[1], (0.4 + 0.3) / 2)
        self.assertAlmostEqual(means[3], (0.5 + 0.6) / 2)
        self.assertAlmostEqual(stds[3], abs(0.5 - 0.6) / 2 ** 0.5)

    def test_legend_counts_the_seeds_still_running(self):
        cells = list(csv.DictReader(io.StringIO(RESULTS))) + [
            {"dir": "runs/A/map=3m/seed3", "finished": "false"}]
        self.assertEqual(utopia_plot.legend_label("A", ["runs/A/map=3m/seed1",
                                                        "runs/A/map=3m/seed2"], cells),
                         "A (2 seeds)")
        self.assertEqual(utopia_plot.legend_label("A", ["runs/A/map=3m/seed1",
                                                        "runs/A/map=3m/seed3"], cells),
                         "A (2 seeds, 1 running)")

    @unittest.skipUnless(HAVE_MATPLOTLIB, "matplotlib is not installed (python3-matplotlib)")
    def test_suite_plots_are_valid_png_and_svg_and_index_shows_them(self):
        with tempfile.TemporaryDirectory() as root:
            self.make_suite(root)
            self.assertEqual(utopia_plot.plot_suite(root, "eval/win_rate"), 0)
            for stem in ("curves_map=3m", "final_bars"):
                with open(os.path.join(root, "plots", stem + ".png"), "rb") as f:
                    self.assertEqual(f.read(8), b"\x89PNG\r\n\x1a\n")
                svg = ElementTree.parse(os.path.join(root, "plots", stem + ".svg")).getroot()
                self.assertTrue(svg.tag.endswith("svg"))
            with open(os.path.join(root, "index.html")) as f:
                page = f.read()
            self.assertIn("<td>map=3m</td>", page)
            self.assertIn("<img src='plots/curves_map=3m.png'", page)
            self.assertIn("<img src='plots/final_bars.png'", page)

    def test_without_matplotlib_index_holds_the_tables(self):
        with tempfile.TemporaryDirectory() as root:
            self.make_suite(root)
            utopia_plot.write_index(root, "eval/win_rate",
                                    utopia_plot.read_csv(os.path.join(root, "summary.csv")),
                                    [], "matplotlib is not installed")
            with open(os.path.join(root, "index.html")) as f:
                page = f.read()
            self.assertIn("No plots:", page)
            self.assertIn("<td>0.6</td>", page)
            self.assertIn("<th>worst_after_threshold</th>", page)
            self.assertIn("<td>150</td><td>0.5</td>", page)


if __name__ == "__main__":
    unittest.main()
