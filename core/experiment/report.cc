#include "core/experiment/report.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>
#include <vector>

#include "core/common/csv.h"
#include "core/common/stats.h"
#include "core/common/xml.h"
#include "core/motion/trajectory.h"

namespace foresight::experiment {
namespace {

using common::XmlEscape;

std::string Fixed(double v, int digits) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

// The best task other than the person's cup at one step (least cost).
double OtherCost(const SwitchRun& run, int step) {
  double best = std::numeric_limits<double>::infinity();
  for (Eigen::Index k = 0; k < run.costs.rows(); ++k) {
    if (k != run.cup) best = std::min(best, run.costs(k, step));
  }
  return best;
}

// Plot frame shared by the two charts: the title, then up to two legend rows above the plot.
struct Frame {
  double width = 760, height = 440, left = 70, right = 20, top = 72, bottom = 70;
  [[nodiscard]] double PlotW() const { return width - left - right; }
  [[nodiscard]] double PlotH() const { return height - top - bottom; }
};

// What the classifier scores, for the markdown reports.
std::string FeaturesSentence(const std::vector<int>& relative_dofs) {
  if (relative_dofs.empty()) {
    return "Classifier features: absolute postures, as the paper's (where the person stands "
           "counts as evidence; --relative takes the pelvis translation relative to the motion's "
           "first posture).\n";
  }
  return "Classifier features: postures with " + motion::JoinDofNames(relative_dofs) +
         " relative to the motion's first posture, as `foresight train` does (where the person "
         "stands does not count as evidence).\n";
}

void Open(const Frame& f, const std::string& title, std::ostream& out) {
  out << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << f.width << "\" height=\""
      << f.height << "\" font-family=\"sans-serif\" font-size=\"12\">\n"
      << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
      << "<text x=\"" << f.width / 2 << "\" y=\"22\" text-anchor=\"middle\" font-size=\"14\">"
      << XmlEscape(title) << "</text>\n";
}

// The legend between the title and the plot, in rows that stay within the plot's width (an
// entry is estimated at 7 px per character of 12 px text).
void Legend(const Frame& f, const std::vector<std::pair<std::string, std::string>>& items,
            const std::vector<std::string>& dashes, std::ostream& out) {
  double x = f.left;
  double y = 42;
  for (size_t i = 0; i < items.size(); ++i) {
    const double w = 40 + 7.0 * static_cast<double>(items[i].first.size());
    if (x > f.left && x + w > f.left + f.PlotW()) {
      x = f.left;
      y += 16;
    }
    out << "<line x1=\"" << x << "\" y1=\"" << y << "\" x2=\"" << x + 22 << "\" y2=\"" << y
        << "\" stroke=\"" << items[i].second << "\" stroke-width=\"4\""
        << (i < dashes.size() && !dashes[i].empty() ? " stroke-dasharray=\"" + dashes[i] + "\""
                                                    : "")
        << "/>\n<text x=\"" << x + 27 << "\" y=\"" << y + 4 << "\">" << XmlEscape(items[i].first)
        << "</text>\n";
    x += w;
  }
}

}  // namespace

void WriteInterferenceCsv(const InterferenceResult& result, std::ostream& out) {
  out << "trajectory,class,conflict,naive_cost,naive_sd,naive_min,naive_max,predicted_cost,"
         "predicted_sd,predicted_min,predicted_max,ratio,reached_goal,final_class\n";
  out << std::setprecision(9);
  for (const InterferenceTrajectory& t : result.trajectories) {
    out << common::CsvField(t.name) << ',' << common::CsvField(t.class_name) << ',' << t.conflict
        << ',' << t.naive_mean << ',' << t.naive_sd << ',' << t.naive_min << ',' << t.naive_max
        << ',' << t.predicted_mean << ',' << t.predicted_sd << ',' << t.predicted_min << ','
        << t.predicted_max << ',' << t.ratio << ',' << (t.reached_goal ? 1 : 0) << ','
        << common::CsvField(t.final_class_name) << '\n';
  }
}

void WriteInterferenceRunsCsv(const InterferenceResult& result, std::ostream& out) {
  out << "trajectory,run,seed,naive_cost,predicted_cost,naive_reached,predicted_reached,"
         "naive_arrival,predicted_arrival,naive_distance,predicted_distance\n";
  out << std::setprecision(9);
  for (const InterferenceRun& r : result.runs) {
    out << common::CsvField(result.trajectories[static_cast<size_t>(r.trajectory)].name) << ','
        << r.run << ',' << r.seed << ',' << r.naive_cost << ',' << r.predicted_cost << ','
        << (r.naive_reached ? 1 : 0) << ',' << (r.predicted_reached ? 1 : 0) << ','
        << r.naive_arrival << ',' << r.predicted_arrival << ',' << r.naive_distance << ','
        << r.predicted_distance << '\n';
  }
}

void WriteInterferenceMarkdown(const InterferenceResult& result, const std::string& title,
                               std::ostream& out) {
  const size_t runs =
      result.trajectories.empty() ? 0 : result.runs.size() / result.trajectories.size();
  out << "# " << title << "\n\n"
      << "Scene `" << result.scene << "`, robot task `" << result.goal << "`: its naive path "
      << "crosses " << result.conflicting << " of the " << result.eligible
      << " motions that leave its start and goal clear; the " << result.trajectories.size()
      << " most conflicting, from as many classes as conflict, are held out of training, " << runs
      << " planner seeds each.\n"
      << FeaturesSentence(result.relative_dofs)
      << "Cost: integral over the executed robot motion of the final prediction's occupancy at "
         "the robot's interference points (occupancy x point x s).\n\n"
      << "| held-out motion | predicted class | naive cost (mean ± sd, min–max) | predicted cost "
         "(mean ± sd, min–max) | predicted / naive | reached goal |\n"
      << "|---|---|---|---|---|---|\n";
  for (const InterferenceTrajectory& t : result.trajectories) {
    out << "| " << t.name << " | " << t.final_class_name << " | " << Fixed(t.naive_mean, 2) << " ± "
        << Fixed(t.naive_sd, 2) << " (" << Fixed(t.naive_min, 2) << "–" << Fixed(t.naive_max, 2)
        << ") | " << Fixed(t.predicted_mean, 3) << " ± " << Fixed(t.predicted_sd, 3) << " ("
        << Fixed(t.predicted_min, 3) << "–" << Fixed(t.predicted_max, 3) << ") | "
        << Fixed(100.0 * t.ratio, 2) << "% | " << (t.reached_goal ? "all runs" : "NOT all")
        << " |\n";
  }
  out << "| **mean** | | " << Fixed(result.mean_naive, 2) << " | "
      << Fixed(result.mean_predicted, 3) << " | " << Fixed(100.0 * result.mean_ratio, 2) << "% | "
      << (result.all_reached ? "all runs" : "NOT all") << " |\n\n"
      << "Paper (Table I): naive 21.5–27.5, predicted 0.41–0.74 (predicted ≤ 3% of naive). "
         "Goal here: predicted ≤ 2% of naive on average, every run reaching its goal.\n";
}

void WriteInterferenceSvg(const InterferenceResult& result, const std::string& title,
                          std::ostream& out) {
  Frame f;
  // Room for the motion names on two lines under the axis.
  f.bottom = 84;
  f.height = 454;
  Open(f, title, out);
  double top = 0.0;
  for (const InterferenceTrajectory& t : result.trajectories) {
    top = std::max({top, t.naive_max, t.predicted_max});
  }
  top = top > 0.0 ? 1.1 * top : 1.0;
  const auto y = [&](double v) { return f.top + f.PlotH() * (1.0 - v / top); };
  for (int i = 0; i <= 5; ++i) {
    const double v = top * i / 5.0;
    out << "<line x1=\"" << f.left << "\" y1=\"" << y(v) << "\" x2=\"" << f.left + f.PlotW()
        << "\" y2=\"" << y(v) << "\" stroke=\"#ddd\"/>\n<text x=\"" << f.left - 6 << "\" y=\""
        << y(v) + 4 << "\" text-anchor=\"end\">" << Fixed(v, 1) << "</text>\n";
  }
  const size_t n = std::max<size_t>(1, result.trajectories.size());
  const double slot = f.PlotW() / static_cast<double>(n);
  const double bar = slot * 0.32;
  for (size_t i = 0; i < result.trajectories.size(); ++i) {
    const InterferenceTrajectory& t = result.trajectories[i];
    const double x0 = f.left + slot * static_cast<double>(i) + slot * 0.16;
    const struct {
      double mean, lo, hi;
      const char* colour;
    } bars[2] = {{t.naive_mean, t.naive_min, t.naive_max, "#d62728"},
                 {t.predicted_mean, t.predicted_min, t.predicted_max, "#1f77b4"}};
    for (int b = 0; b < 2; ++b) {
      const double x = x0 + b * bar;
      out << "<rect x=\"" << x << "\" y=\"" << y(bars[b].mean) << "\" width=\"" << bar * 0.9
          << "\" height=\"" << y(0.0) - y(bars[b].mean) << "\" fill=\"" << bars[b].colour
          << "\"/>\n<line x1=\"" << x + bar * 0.45 << "\" y1=\"" << y(bars[b].lo) << "\" x2=\""
          << x + bar * 0.45 << "\" y2=\"" << y(bars[b].hi) << "\" stroke=\"black\"/>\n<text x=\""
          << x + bar * 0.45 << "\" y=\"" << y(bars[b].hi) - 4 << "\" text-anchor=\"middle\" "
          << "font-size=\"10\">" << Fixed(bars[b].mean, b == 0 ? 1 : 2) << "</text>\n";
    }
    // "class_6/compound_6.csv trajectory 9": the file over the rest, to fit the bar's slot.
    const size_t space = t.name.find(' ');
    const double lx = x0 + bar;
    out << "<text x=\"" << lx << "\" y=\"" << f.top + f.PlotH() + 16
        << "\" text-anchor=\"middle\" font-size=\"10\">" << XmlEscape(t.name.substr(0, space));
    if (space != std::string::npos) {
      out << "<tspan x=\"" << lx << "\" dy=\"12\">" << XmlEscape(t.name.substr(space + 1))
          << "</tspan>";
    }
    out << "</text>\n";
  }
  out << "<line x1=\"" << f.left << "\" y1=\"" << y(0.0) << "\" x2=\"" << f.left + f.PlotW()
      << "\" y2=\"" << y(0.0) << "\" stroke=\"black\"/>\n<text x=\"18\" y=\""
      << f.top + f.PlotH() / 2 << "\" transform=\"rotate(-90 18 " << f.top + f.PlotH() / 2
      << ")\" text-anchor=\"middle\">interference cost (occupancy x point x s)</text>\n"
      << "<text x=\"" << f.left + f.PlotW() / 2 << "\" y=\"" << f.height - 14
      << "\" text-anchor=\"middle\">held-out motion (bars: mean over runs; whiskers: min-max); "
         "predicted / naive = "
      << Fixed(100.0 * result.mean_ratio, 2) << "%</text>\n";
  Legend(f, {{"naive", "#d62728"}, {"predicted", "#1f77b4"}}, {}, out);
  out << "</svg>\n";
}

void WriteSwitchCsv(const SwitchResult& result, std::ostream& out) {
  out << "trajectory,cup,class,mode,switch_step,first_task,arrived_task,arrival_step\n";
  for (const SwitchRun& r : result.runs) {
    const CupClass& cup = result.cups[static_cast<size_t>(r.cup)];
    out << common::CsvField(r.trajectory) << ',' << common::CsvField(cup.goal) << ','
        << common::CsvField(cup.class_name) << ',' << planning::ToString(r.mode) << ','
        << r.switch_step << ','
        << (r.first_task >= 0 ? common::CsvField(result.tasks[static_cast<size_t>(r.first_task)])
                              : "none")
        << ','
        << (r.arrived_task >= 0
                ? common::CsvField(result.tasks[static_cast<size_t>(r.arrived_task)])
                : "none")
        << ',' << r.arrival_step << '\n';
  }
}

void WriteSwitchStepsCsv(const SwitchResult& result, std::ostream& out) {
  out << "trajectory,mode,step";
  for (const std::string& task : result.tasks) out << ",cost_" << common::CsvField(task);
  out << ",winner";
  for (const std::string& task : result.tasks) out << ",interference_" << common::CsvField(task);
  for (const std::string& c : result.classes) out << ",p_" << common::CsvField(c);
  out << '\n' << std::setprecision(9);
  // An empty field for a value that is not finite or not recorded.
  const auto value = [&out](const Eigen::MatrixXd& m, Eigen::Index row, Eigen::Index col) {
    out << ',';
    if (row < m.rows() && col < m.cols() && std::isfinite(m(row, col))) out << m(row, col);
  };
  for (const SwitchRun& r : result.runs) {
    for (Eigen::Index i = 0; i < r.costs.cols(); ++i) {
      out << common::CsvField(r.trajectory) << ',' << planning::ToString(r.mode) << ',' << i + 1;
      for (Eigen::Index k = 0; k < r.costs.rows(); ++k) value(r.costs, k, i);
      const int w = r.winners[static_cast<size_t>(i)];
      out << ',' << (w >= 0 ? common::CsvField(result.tasks[static_cast<size_t>(w)]) : "none");
      for (Eigen::Index k = 0; k < r.costs.rows(); ++k) value(r.interference, k, i);
      for (size_t c = 0; c < result.classes.size(); ++c) {
        value(r.posteriors, static_cast<Eigen::Index>(c), i);
      }
      out << '\n';
    }
  }
}

void WriteSwitchMarkdown(const SwitchResult& result, const std::string& title, std::ostream& out) {
  out << "# " << title << "\n\nScene `" << result.scene << "`. Cup classes (nearest mean final "
      << "hand position):";
  for (const CupClass& c : result.cups) {
    out << " `" << c.goal << "` <- class `" << c.class_name << "` (" << Fixed(100.0 * c.distance, 1)
        << " cm)";
  }
  out << ".\nRobot start: on its naive path to the person's cup, where that cup is the nearer "
         "task (share of the way, joint-space margin):";
  for (const CupClass& c : result.cups) {
    out << " `" << c.goal << "` " << Fixed(100.0 * c.start_share, 0) << "% ("
        << Fixed(c.start_margin, 2) << " rad)";
  }
  out << ".\n"
      << FeaturesSentence(result.relative_dofs)
      << "Switch step: first replanning step (1-based) from which the robot's winning task "
         "is the cup the person does not reach for, to the end (never: -1).\n\n"
      << "| held-out motion | person's cup | current: first task | current: switch step | "
         "predicted: first task | predicted: switch step | current / predicted |\n"
      << "|---|---|---|---|---|---|---|\n";
  int met = 0, pairs = 0, measurable = 0, measurable_met = 0;
  for (size_t i = 0; i + 1 < result.runs.size(); i += 2) {
    const SwitchRun& c = result.runs[i];
    const SwitchRun& p = result.runs[i + 1];
    std::string ratio = "n/a";
    bool ok = false;
    if (p.switch_step > 0 && c.switch_step > 0) {
      ratio = Fixed(static_cast<double>(c.switch_step) / p.switch_step, 2) + "x";
      ok = c.switch_step >= 3 * p.switch_step;
    } else if (p.switch_step > 0) {
      ratio = "current never";
      ok = true;
    }
    ++pairs;
    met += ok ? 1 : 0;
    // A switch exists to measure only when the current-occupancy robot started on the person's cup.
    if (c.first_task == c.cup) {
      ++measurable;
      measurable_met += ok ? 1 : 0;
    }
    const auto task = [&](int k) {
      return k >= 0 ? result.tasks[static_cast<size_t>(k)] : std::string("none");
    };
    out << "| " << c.trajectory << " | " << result.cups[static_cast<size_t>(c.cup)].goal << " | "
        << task(c.first_task) << " | " << c.switch_step << " | " << task(p.first_task) << " | "
        << p.switch_step << " | " << ratio << " |\n";
  }
  out << "\nPredicted switches at least 3x earlier than current for " << met << " of " << pairs
      << " held-out motions; for " << measurable_met << " of the " << measurable
      << " where the current-occupancy robot first went for the person's cup (elsewhere it never "
         "chose that cup, so there is no switch to compare). Paper (Fig. 9): current step 13, "
         "predicted step 4.\n";
  if (result.goal_occupancy.size() == 0) return;
  // Which classes' predicted volumes hold each cup: with the posterior spread over them, a robot
  // at that cup carries their share of this occupancy at every waypoint.
  out << "\nRobot interference points at each goal inside each class's swept volume:\n\n"
      << "| goal |";
  for (const std::string& c : result.classes) out << ' ' << c << " |";
  out << "\n|---|";
  for (size_t c = 0; c < result.classes.size(); ++c) out << "---|";
  out << '\n';
  for (Eigen::Index k = 0; k < result.goal_occupancy.rows(); ++k) {
    out << "| " << result.tasks[static_cast<size_t>(k)] << " |";
    for (Eigen::Index c = 0; c < result.goal_occupancy.cols(); ++c) {
      out << ' ' << Fixed(result.goal_occupancy(k, c), 0) << " |";
    }
    out << '\n';
  }
}

void WriteSwitchSvg(const SwitchResult& result, const std::string& title, std::ostream& out) {
  const Frame f;
  Open(f, title, out);
  const int steps = result.runs.empty() ? 1 : static_cast<int>(result.runs.front().costs.cols());
  const planning::InterferenceMode modes[2] = {planning::InterferenceMode::kCurrent,
                                               planning::InterferenceMode::kPredicted};
  // Median over motions, per mode and step, of the person's cup's cost and the other cup's.
  std::vector<std::vector<double>> series[2][2];
  double lo = std::numeric_limits<double>::infinity(), hi = 0.0;
  constexpr double kFloor = 1e-3;
  std::vector<double> switches[2];
  for (int m = 0; m < 2; ++m) {
    for (int which = 0; which < 2; ++which) series[m][which].assign(static_cast<size_t>(steps), {});
    for (const SwitchRun& r : result.runs) {
      if (r.mode != modes[m]) continue;
      if (r.switch_step > 0) switches[m].push_back(r.switch_step);
      for (int i = 0; i < steps && i < r.costs.cols(); ++i) {
        // Runs that reached a goal stop planning: no cost after that.
        if (std::isfinite(r.costs(r.cup, i)))
          series[m][0][static_cast<size_t>(i)].push_back(r.costs(r.cup, i));
        const double other = OtherCost(r, i);
        if (std::isfinite(other)) series[m][1][static_cast<size_t>(i)].push_back(other);
      }
    }
  }
  std::vector<double> med[2][2];
  const int shown = steps;
  for (int m = 0; m < 2; ++m) {
    for (int which = 0; which < 2; ++which) {
      med[m][which].resize(static_cast<size_t>(shown));
      for (int i = 0; i < shown; ++i) {
        if (series[m][which][static_cast<size_t>(i)].empty()) continue;
        const double v = std::max(kFloor, common::Median(series[m][which][static_cast<size_t>(i)]));
        med[m][which][static_cast<size_t>(i)] = v;
        lo = std::min(lo, v);
        hi = std::max(hi, v);
      }
    }
  }
  if (!(hi > 0.0)) hi = 1.0;
  if (!(lo < hi)) lo = hi / 10.0;
  const double l0 = std::floor(std::log10(lo)), l1 = std::ceil(std::log10(hi));
  const auto y = [&](double v) {
    return f.top + f.PlotH() * (1.0 - (std::log10(v) - l0) / std::max(1.0, l1 - l0));
  };
  const auto x = [&](double step) {
    return f.left + f.PlotW() * (step - 1.0) / std::max(1, shown - 1);
  };
  for (double e = l0; e <= l1; e += 1.0) {
    const double v = std::pow(10.0, e);
    out << "<line x1=\"" << f.left << "\" y1=\"" << y(v) << "\" x2=\"" << f.left + f.PlotW()
        << "\" y2=\"" << y(v) << "\" stroke=\"#ddd\"/>\n<text x=\"" << f.left - 6 << "\" y=\""
        << y(v) + 4 << "\" text-anchor=\"end\">1e" << static_cast<int>(e) << "</text>\n";
  }
  for (int i = 1; i <= shown; ++i) {
    out << "<text x=\"" << x(i) << "\" y=\"" << f.top + f.PlotH() + 16
        << "\" text-anchor=\"middle\" font-size=\"10\">" << i << "</text>\n";
  }
  const char* colours[2] = {"#d62728", "#1f77b4"};  // person's cup, other cup
  const char* dashes[2] = {"6,4", ""};              // current, predicted
  for (int m = 0; m < 2; ++m) {
    for (int which = 0; which < 2; ++which) {
      out << "<polyline fill=\"none\" stroke=\"" << colours[which] << "\" stroke-width=\"2\""
          << (dashes[m][0] ? std::string(" stroke-dasharray=\"") + dashes[m] + "\"" : "")
          << " points=\"";
      for (int i = 0; i < shown; ++i) {
        if (series[m][which][static_cast<size_t>(i)].empty()) continue;
        out << x(i + 1) << ',' << y(med[m][which][static_cast<size_t>(i)]) << ' ';
      }
      out << "\"/>\n";
    }
    if (!switches[m].empty()) {
      const double s = common::Median(switches[m]);
      out << "<line x1=\"" << x(s) << "\" y1=\"" << f.top << "\" x2=\"" << x(s) << "\" y2=\""
          << f.top + f.PlotH() << "\" stroke=\"black\" stroke-width=\"1\""
          << (dashes[m][0] ? std::string(" stroke-dasharray=\"") + dashes[m] + "\"" : "")
          << "/>\n<text x=\"" << x(s) + 4 << "\" y=\"" << f.top + f.PlotH() - 8 - 14 * m << "\">"
          << planning::ToString(modes[m]) << " switch, step " << Fixed(s, 1) << "</text>\n";
    }
  }
  out << "<text x=\"18\" y=\"" << f.top + f.PlotH() / 2 << "\" transform=\"rotate(-90 18 "
      << f.top + f.PlotH() / 2 << ")\" text-anchor=\"middle\">task cost (median over motions, "
      << "log)</text>\n<text x=\"" << f.left + f.PlotW() / 2 << "\" y=\"" << f.height - 14
      << "\" text-anchor=\"middle\">replanning step</text>\n";
  Legend(f,
         {{"person's cup, current", colours[0]},
          {"other cup, current", colours[1]},
          {"person's cup, predicted", colours[0]},
          {"other cup, predicted", colours[1]}},
         {dashes[0], dashes[0], "", ""}, out);
  out << "</svg>\n";
}

}  // namespace foresight::experiment
