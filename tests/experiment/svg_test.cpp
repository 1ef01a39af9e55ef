// The SVG line-plot writer and the run plots.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <sstream>

#include "lancio/host/experiment.hpp"

namespace lancio::experiment {
namespace {

std::size_t count(const std::string& s, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t p = s.find(what); p != std::string::npos; p = s.find(what, p + 1)) ++n;
  return n;
}

// Every point of every polyline, as numbers.
std::vector<std::vector<std::pair<double, double>>> polylines(const std::string& svg) {
  std::vector<std::vector<std::pair<double, double>>> out;
  const std::regex re("<polyline [^>]*points=\"([^\"]*)\"/>");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), re); it != std::sregex_iterator(); ++it) {
    std::vector<std::pair<double, double>> pts;
    std::stringstream ss((*it)[1].str());
    std::string pair;
    while (ss >> pair) {
      const auto comma = pair.find(',');
      pts.emplace_back(std::stod(pair.substr(0, comma)), std::stod(pair.substr(comma + 1)));
    }
    out.push_back(pts);
  }
  return out;
}

std::string read(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

TEST(Svg, OnePolylinePerSeriesWithPoints) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<PlotPanel> panels(2);
  panels[0].y_label = "X (m)";
  panels[0].series = {{"a", "#f00", false, {0, 1, 2, 3}, {0.1, 0.2, nan, 0.4}},  // the NaN point is left out
                      {"b & <c>", "#00f", true, {0, 1, 2, 3}, {0.1, 0.1, 0.1, 0.1}}};
  panels[1].y_label = "Y (m)";
  panels[1].series = {{"a", "#f00", false, {0, 1}, {nan, nan}},  // nothing finite: no polyline
                      {"b", "#00f", true, {0, 1, 2}, {5, 6, 7}}};
  const std::string svg = render_svg("title <1> & more", "time (s)", panels);
  EXPECT_EQ(svg.rfind("<?xml", 0), 0u);
  EXPECT_EQ(count(svg, "<svg "), 1u);
  EXPECT_EQ(svg.substr(svg.size() - 7), "</svg>\n");
  EXPECT_EQ(count(svg, "<polyline"), 3u);
  EXPECT_EQ(count(svg, "stroke-dasharray=\"6,3\" points="), 2u);  // the dashed series
  EXPECT_NE(svg.find("title &lt;1&gt; &amp; more"), std::string::npos);
  EXPECT_NE(svg.find("b &amp; &lt;c&gt;"), std::string::npos);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
  const auto lines = polylines(svg);
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_EQ(lines[0].size(), 3u);
  EXPECT_EQ(lines[1].size(), 4u);
  EXPECT_EQ(lines[2].size(), 3u);
  // Inside the 900-wide canvas, increasing in x, and a higher value is drawn higher (smaller y).
  for (const auto& l : lines)
    for (std::size_t i = 0; i < l.size(); ++i) {
      EXPECT_GE(l[i].first, 0);
      EXPECT_LE(l[i].first, 900);
      if (i) {
        EXPECT_GT(l[i].first, l[i - 1].first);
      }
    }
  EXPECT_LT(lines[2][2].second, lines[2][0].second);
}

TEST(Svg, RunPlots) {
  Trajectory tr;
  for (int k = 0; k < 50; ++k) {
    const double s = k / 49.0;
    tr.predicted.push_back({0.1141 + 0.01 * s, 0.5582 + 0.05 * s, 0.2639 + 0.02 * s});
    tr.actual.push_back(Vec3{0.1141 + 0.011 * s, 0.5582 + 0.049 * s, 0.2639 + 0.02 * s});
  }
  const Vec3 settled = *tr.actual.back();
  for (int k = 0; k < 30; ++k) tr.actual.push_back(k == 5 ? std::nullopt : std::optional<Vec3>(settled));
  const auto dir = std::filesystem::temp_directory_path() / ("experiment_svg_" + std::to_string(::getpid()));
  const auto paths = write_run_plots(dir.string(), "narx-05-50", "narx, target 05, 50 steps", tr);
  EXPECT_EQ(paths[0], (dir / "narx-05-50-palm.svg").string());
  EXPECT_EQ(paths[1], (dir / "narx-05-50-diff.svg").string());
  const std::string palm = read(paths[0]), diff = read(paths[1]);
  // Figure 4.12: predicted and actual per axis; Figure 4.13: their difference per axis.
  EXPECT_EQ(count(palm, "<polyline"), 6u);
  EXPECT_EQ(count(diff, "<polyline"), 3u);
  const auto p = polylines(palm);
  ASSERT_EQ(p.size(), 6u);
  EXPECT_EQ(p[0].size(), 50u);  // predicted: the plan's steps
  EXPECT_EQ(p[1].size(), 79u);  // actual: the steps and the settling window, less the missing sample
  EXPECT_EQ(polylines(diff)[0].size(), 50u);
  EXPECT_NE(palm.find("X (m)"), std::string::npos);
  EXPECT_NE(diff.find("dY (mm)"), std::string::npos);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace lancio::experiment
