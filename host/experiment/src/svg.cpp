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

std::string render_views(const std::string& title, const std::vector<View>& views) {
  const int vw = 460, vh = 420, top = 50, left = 70, gap = 80, legend_line = 16;
  int legend_rows = 0;
  for (const auto& v : views)
    legend_rows = std::max<int>(
        legend_rows, static_cast<int>(v.paths.size() + (v.region.empty() ? 0 : 1) +
                                      std::count_if(v.marks.begin(), v.marks.end(),
                                                    [](const ViewMark& m) { return !m.label.empty(); })));
  const int n = std::max<int>(1, static_cast<int>(views.size()));
  const int W = left + n * vw + (n - 1) * gap + 20;
  const int H = top + vh + 50 + legend_rows * legend_line + 10;
  std::string svg = fmt::format(
      "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" viewBox=\"0 0 {0} {1}\" "
      "font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
      "<text x=\"{2}\" y=\"22\" font-size=\"15\">{3}</text>\n",
      W, H, left, escape(title));
  for (int vi = 0; vi < static_cast<int>(views.size()); ++vi) {
    const View& v = views[static_cast<std::size_t>(vi)];
    const int x0 = left + vi * (vw + gap);
    // One scale for both axes (distances read true), the data's box with a 5 % pad, centred.
    double xl = std::numeric_limits<double>::infinity(), xh = -xl, yl = xl, yh = -xl;
    auto grow = [&](const std::array<double, 2>& p) {
      if (!std::isfinite(p[0]) || !std::isfinite(p[1])) return;
      xl = std::min(xl, p[0]), xh = std::max(xh, p[0]), yl = std::min(yl, p[1]), yh = std::max(yh, p[1]);
    };
    for (const auto& p : v.paths)
      for (const auto& q : p.points) grow(q);
    for (const auto& m : v.marks) grow(m.at);
    for (const auto& q : v.region) grow(q);
    if (!std::isfinite(xl)) xl = 0, xh = 1, yl = 0, yh = 1;
    double span = std::max({xh - xl, yh - yl, 0.01}) * 1.1;
    const double cx = 0.5 * (xl + xh), cy = 0.5 * (yl + yh);
    const double scale = std::min(vw, vh) / span;
    auto X = [&](double x) { return x0 + vw / 2.0 + (x - cx) * scale; };
    auto Y = [&](double y) { return top + vh / 2.0 - (y - cy) * scale; };
    svg += fmt::format("<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#888\"/>\n",
                       x0, top, vw, vh);
    svg += fmt::format("<text x=\"{}\" y=\"{}\" font-size=\"13\">{}</text>\n", x0, top - 8, escape(v.title));
    for (int g = 0; g <= 4; ++g) {
      const double xv = cx - vw / 2.0 / scale + g * (vw / scale) / 4.0;
      const double yv = cy - vh / 2.0 / scale + g * (vh / scale) / 4.0;
      svg += fmt::format("<text x=\"{:.1f}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n", X(xv),
                         top + vh + 14, tick_label(xv, vw / scale));
      svg += fmt::format("<text x=\"{}\" y=\"{:.1f}\" text-anchor=\"end\">{}</text>\n", x0 - 4, Y(yv) + 4,
                         tick_label(yv, vh / scale));
    }
    svg += fmt::format("<text x=\"{:.1f}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n", x0 + vw / 2.0,
                       top + vh + 30, escape(v.x_label));
    svg += fmt::format(
        "<text x=\"{}\" y=\"{:.1f}\" text-anchor=\"middle\" transform=\"rotate(-90 {} {:.1f})\">{}</text>\n",
        x0 - 50, top + vh / 2.0, x0 - 50, top + vh / 2.0, escape(v.y_label));
    int ly = top + vh + 50;
    auto legend = [&](const std::string& color, const std::string& label, const std::string& glyph) {
      svg += fmt::format("{}<text x=\"{}\" y=\"{}\">{}</text>\n", glyph, x0 + 36, ly, escape(label));
      (void)color;
      ly += legend_line;
    };
    if (v.region.size() >= 3) {
      std::string pts;
      for (const auto& q : v.region) pts += fmt::format("{:.1f},{:.1f} ", X(q[0]), Y(q[1]));
      svg += fmt::format(
          "<polygon points=\"{}\" fill=\"#2ca02c\" fill-opacity=\"0.15\" stroke=\"#2ca02c\"/>\n", pts);
      legend("#2ca02c", v.region_label,
             fmt::format(
                 "<rect x=\"{}\" y=\"{}\" width=\"30\" height=\"10\" fill=\"#2ca02c\" fill-opacity=\"0.15\" "
                 "stroke=\"#2ca02c\"/>",
                 x0, ly - 9));
    }
    for (const auto& p : v.paths) {
      std::string pts;
      for (const auto& q : p.points)
        if (std::isfinite(q[0]) && std::isfinite(q[1]))
          pts += fmt::format("{:.1f},{:.1f} ", X(q[0]), Y(q[1]));
      if (!pts.empty())
        svg += fmt::format("<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"1.5\"{} points=\"{}\"/>\n",
                           escape(p.color), p.dashed ? " stroke-dasharray=\"6,3\"" : "", pts);
      legend(p.color, p.label,
             fmt::format("<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"{}\" stroke-width=\"2\"{}/>",
                         x0, ly - 4, x0 + 30, ly - 4, escape(p.color),
                         p.dashed ? " stroke-dasharray=\"6,3\"" : ""));
    }
    auto glyph = [&](char shape, double x, double y, const std::string& color) {
      switch (shape) {
        case 'x':
          return fmt::format(
              "<path d=\"M{0:.1f},{1:.1f} l8,8 M{0:.1f},{2:.1f} l8,-8\" stroke=\"{3}\" stroke-width=\"2\"/>",
              x - 4, y - 4, y + 4, escape(color));
        case '+':
          return fmt::format(
              "<path d=\"M{0:.1f},{1:.1f} h10 M{2:.1f},{3:.1f} v10\" stroke=\"{4}\" stroke-width=\"2\"/>",
              x - 5, y, x, y - 5, escape(color));
        case 's':
          return fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"8\" height=\"8\" fill=\"{}\"/>", x - 4,
                             y - 4, escape(color));
        default:
          return fmt::format("<circle cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"4\" fill=\"{}\"/>", x, y,
                             escape(color));
      }
    };
    for (const auto& m : v.marks) {
      if (!std::isfinite(m.at[0]) || !std::isfinite(m.at[1])) continue;
      svg += glyph(m.shape, X(m.at[0]), Y(m.at[1]), m.color) + "\n";
      if (!m.label.empty()) legend(m.color, m.label, glyph(m.shape, x0 + 15, ly - 4, m.color));  // "": no row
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

namespace lancio::experiment {

std::string write_throw_views(const std::string& plots_dir, const ThrowRun& r, const Vec3& setup_palm,
                              const std::string& title) {
  std::filesystem::create_directories(plots_dir);
  // Side view: Z (forward) across, Y (up) up. Top view: Z across, X up (the floor seen from above).
  auto side = [](const Vec3& p) { return std::array<double, 2>{p[2], p[1]}; };
  auto top = [](const Vec3& p) { return std::array<double, 2>{p[2], p[0]}; };
  auto path_of = [](const std::vector<Vec3>& pts, auto proj) {
    std::vector<std::array<double, 2>> out;
    for (const auto& p : pts) out.push_back(proj(p));
    return out;
  };
  std::vector<Vec3> actual;
  for (const auto& a : r.trajectory.actual)
    if (a) actual.push_back(*a);
  // The parabola the plan predicts: from its release state to the target's plane.
  std::vector<Vec3> parabola;
  const double g = 9.81;
  for (int i = 0; i <= 40 && r.flight_time_s > 0; ++i) {
    const double t = r.flight_time_s * i / 40.0;
    parabola.push_back({r.release_point[0] + r.release_velocity[0] * t,
                        r.release_point[1] + r.release_velocity[1] * t - g * t * t / 2,
                        r.release_point[2] + r.release_velocity[2] * t});
  }
  std::vector<View> views(2);
  for (int v = 0; v < 2; ++v) {
    auto proj = [&](const Vec3& p) { return v == 0 ? side(p) : top(p); };
    View& view = views[static_cast<std::size_t>(v)];
    view.title = v == 0 ? "side view" : "top view (the floor from above)";
    view.x_label = "Z (m, forward)";
    view.y_label = v == 0 ? "Y (m, up)" : "X (m)";
    view.paths.push_back({"palm, planned (model)", "#d62728", true, path_of(r.trajectory.predicted, proj)});
    view.paths.push_back({"palm, actual (TRUTH)", "#1f77b4", false, path_of(actual, proj)});
    view.paths.push_back({"ball, predicted", "#ff7f0e", true, path_of(parabola, proj)});
    view.paths.push_back({"ball, actual (BALL)", "#2ca02c", false, path_of(r.ball_path, proj)});
    view.marks.push_back({"setup palm", "#7f7f7f", proj(setup_palm), 's'});
    view.marks.push_back({"release, planned", "#d62728", proj(r.release_point), '+'});
    if (!r.ball_path.empty())
      view.marks.push_back({"release, actual", "#1f77b4", proj(r.ball_path.front()), '+'});
    view.marks.push_back({"target", "#000000", proj(r.target.xyz), 'x'});
    if (r.landing) view.marks.push_back({"landing", "#2ca02c", proj(*r.landing), 'o'});
  }
  std::string head = title;
  if (r.landing_error_m)
    head += fmt::format(": landed {:.0f} mm from the target", *r.landing_error_m * 1000.0);
  const std::string path = (std::filesystem::path(plots_dir) / (r.id + "-throw.svg")).string();
  std::ofstream f(path);
  f << render_views(head, views);
  if (!f) throw std::runtime_error("cannot write " + path);
  return path;
}

}  // namespace lancio::experiment
