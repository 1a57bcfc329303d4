// `utopia report DIR`: a suite directory's runs aggregated per (label, group) at the
// report's budgets: mean and standard deviation over seeds, the IQM with a 95%
// stratified-bootstrap interval, env steps to the threshold, wall time and SPS.
// Writes results.csv (one row per cell and budget), summary.csv (one per label, group
// and budget) and results.md, then draws the plots and index.html with
// python/utopia_plot.py (matplotlib).
#pragma once

#include <string>
#include <vector>

namespace utopia::bench {

struct ReportResult {
  std::vector<std::string> written;  // files
  std::string plot_problem;          // "" when the plots and index.html were drawn
};

ReportResult write_report(const std::string& suite_dir);

// The Python that draws plots: $UTOPIA_PYTHON, else Debian's /usr/bin/python3 (where
// python3-matplotlib installs), else python3 on PATH.
std::string plotting_python();
std::string plot_script();

// Runs the plotting script with `args`; "" on success, else what went wrong.
std::string run_plot_script(const std::vector<std::string>& args);

}  // namespace utopia::bench
