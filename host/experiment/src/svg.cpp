// A small self-contained SVG line-plot writer (the style of host/eval's trial plots) and the run plots built
// on it.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include "lancio/host/experiment.hpp"

namespace lancio::experiment {

namespace {

std::string escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '&':
        o += "&amp;";
        break;
      case '<':
        o += "&lt;";
        break;
      case '>':
        o += "&gt;";
        break;
      case '"':
        o += "&quot;";
        break;
      default:
        o += c;
    }
  }
  return o;
}

// Axis tick labels: enough decimals to tell the ticks apart.
std::string tick_label(double v, double span) {
  const int decimals =
      span <= 0 ? 4 : std::clamp(static_cast<int>(std::ceil(-std::log10(span / 4.0))) + 1, 0, 6);
  return fmt::format("{:.{}f}", v, decimals);
}

}  // namespace

std::string render_svg(const std::string& title, const std::string& x_label,
                       const std::vector<PlotPanel>& panels) {
  const int W = 900, panel_h = 200, top = 40, left = 90, right = 20, gap = 40, legend_h = 30;
  const int n = std::max<int>(1, static_cast<int>(panels.size()));
  const int H = top + n * panel_h + (n - 1) * gap + 30 + legend_h;
  const double pw = W - left - right;

  // The shared x range over every finite point.
  double x_lo = std::numeric_limits<double>::infinity(), x_hi = -x_lo;
  for (const auto& p : panels)
    for (const auto& s : p.series)
      for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i)
        if (std::isfinite(s.x[i]) && std::isfinite(s.y[i]))
          x_lo = std::min(x_lo, s.x[i]), x_hi = std::max(x_hi, s.x[i]);
  if (!(x_hi > x_lo)) {
    if (!std::isfinite(x_lo)) x_lo = 0;
    x_hi = x_lo + 1;
  }

  std::string svg = fmt::format(
      "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" viewBox=\"0 0 {0} {1}\" "
      "font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
      "<text x=\"{2}\" y=\"22\" font-size=\"15\">{3}</text>\n",
      W, H, left, escape(title));
  auto X = [&](double v) { return left + pw * (v - x_lo) / (x_hi - x_lo); };
  for (int pi = 0; pi < static_cast<int>(panels.size()); ++pi) {
    const auto& panel = panels[static_cast<std::size_t>(pi)];
    const int y0 = top + pi * (panel_h + gap);
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (const auto& s : panel.series)
      for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i)
        if (std::isfinite(s.x[i]) && std::isfinite(s.y[i]))
          lo = std::min(lo, s.y[i]), hi = std::max(hi, s.y[i]);
    if (!std::isfinite(lo)) lo = 0, hi = 1;
    if (!(hi > lo)) lo -= 0.001, hi += 0.001;  // a flat line: 1 mm either side
    const double pad = 0.05 * (hi - lo);
    lo -= pad, hi += pad;
    auto Y = [&](double v) { return y0 + panel_h * (1.0 - (v - lo) / (hi - lo)); };
    svg += fmt::format("<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#888\"/>\n",
                       left, y0, pw, panel_h);
    for (int g = 0; g <= 4; ++g) {
      const double v = lo + (hi - lo) * g / 4.0;
      svg += fmt::format("<text x=\"{}\" y=\"{:.1f}\" text-anchor=\"end\">{}</text>\n", left - 4, Y(v) + 4,
                         tick_label(v, hi - lo));
      const double xv = x_lo + (x_hi - x_lo) * g / 4.0;
      svg += fmt::format("<text x=\"{:.1f}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n", X(xv),
                         y0 + panel_h + 14, tick_label(xv, x_hi - x_lo));
    }
    if (lo < 0 && hi > 0)  // the zero line of a difference plot
      svg += fmt::format("<line x1=\"{}\" y1=\"{:.1f}\" x2=\"{}\" y2=\"{:.1f}\" stroke=\"#ccc\"/>\n", left,
                         Y(0), left + pw, Y(0));
    svg += fmt::format("<text x=\"12\" y=\"{}\" font-size=\"13\">{}</text>\n", y0 + panel_h / 2,
                       escape(panel.y_label));
    for (const auto& s : panel.series) {
      std::string points;
      for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i)
        if (std::isfinite(s.x[i]) && std::isfinite(s.y[i]))
          points += fmt::format("{:.1f},{:.1f} ", X(s.x[i]), Y(s.y[i]));
      if (points.empty()) continue;
      points.pop_back();
      svg += fmt::format("<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"1.5\"{} points=\"{}\"/>\n",
                         escape(s.color), s.dashed ? " stroke-dasharray=\"6,3\"" : "", points);
    }
  }
  const int axis_y = top + n * panel_h + (n - 1) * gap + 30;
  svg += fmt::format("<text x=\"{:.1f}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n", left + pw / 2, axis_y,
                     escape(x_label));
  // The legend: the series of the first panel (every panel has the same ones in the plots made here).
  if (!panels.empty()) {
    int lx = left;
    const int ly = H - 12;
    for (const auto& s : panels.front().series) {
      svg += fmt::format("<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"{}\" stroke-width=\"2\"{}/>",
                         lx, ly - 4, lx + 30, ly - 4, escape(s.color),
                         s.dashed ? " stroke-dasharray=\"6,3\"" : "");
      svg += fmt::format("<text x=\"{}\" y=\"{}\">{}</text>\n", lx + 36, ly, escape(s.label));
      lx += 60 + 7 * static_cast<int>(s.label.size());
    }
  }
  svg += "</svg>\n";
  return svg;
}

std::array<std::string, 2> write_run_plots(const std::string& plots_dir, const std::string& id,
                                           const std::string& title, const Trajectory& tr) {
  std::filesystem::create_directories(plots_dir);
  const char* axes[] = {"X (m)", "Y (m)", "Z (m)"};
  const char* diff_axes[] = {"dX (mm)", "dY (mm)", "dZ (mm)"};
  const double nan = std::numeric_limits<double>::quiet_NaN();
  // Row k of either trajectory is the palm at the end of step k: time (k + 1) * 10 ms from the plan's start.
  auto time_of = [](std::size_t k) { return static_cast<double>(k + 1) * kTickS; };
  std::vector<PlotPanel> palm(3), diff(3);
  for (std::size_t a = 0; a < 3; ++a) {
    PlotSeries pred{"predicted (model)", "#d62728", true, {}, {}};
    PlotSeries act{"actual (TRUTH)", "#1f77b4", false, {}, {}};
    PlotSeries d{"actual - predicted", "#2ca02c", false, {}, {}};
    for (std::size_t k = 0; k < tr.predicted.size(); ++k) {
      pred.x.push_back(time_of(k));
      pred.y.push_back(tr.predicted[k][a]);
    }
    for (std::size_t k = 0; k < tr.actual.size(); ++k) {
      act.x.push_back(time_of(k));
      act.y.push_back(tr.actual[k] ? (*tr.actual[k])[a] : nan);
      if (k < tr.predicted.size()) {
        d.x.push_back(time_of(k));
        d.y.push_back(tr.actual[k] ? 1000.0 * ((*tr.actual[k])[a] - tr.predicted[k][a]) : nan);
      }
    }
    palm[a].y_label = axes[a];
    palm[a].series = {pred, act};
    diff[a].y_label = diff_axes[a];
    diff[a].series = {d};
  }
  const std::array<std::string, 2> paths = {(std::filesystem::path(plots_dir) / (id + "-palm.svg")).string(),
                                            (std::filesystem::path(plots_dir) / (id + "-diff.svg")).string()};
  const std::string texts[2] = {
      render_svg(title + ": predicted vs actual palm", "time from the plan's start (s)", palm),
      render_svg(title + ": actual - predicted palm", "time from the plan's start (s)", diff)};
  for (int i = 0; i < 2; ++i) {
    std::ofstream f(paths[static_cast<std::size_t>(i)], std::ios::binary | std::ios::trunc);
    f << texts[i];
    f.close();
    if (!f) throw std::runtime_error(paths[static_cast<std::size_t>(i)] + ": cannot write the plot");
  }
  return paths;
}

}  // namespace lancio::experiment
