#pragma once

#include <ostream>
#include <string>

#include "core/experiment/experiment.h"

namespace foresight::experiment {

// Writes "trajectory,class,conflict,naive_cost,naive_sd,naive_min,naive_max,predicted_cost,
// predicted_sd,predicted_min,predicted_max,ratio,reached_goal,final_class": one row per held-out
// motion; costs are means over the runs (occupancy x point x s), ratio = predicted / naive,
// reached_goal 1 when every run of both modes ended at the goal.
void WriteInterferenceCsv(const InterferenceResult& result, std::ostream& out);
// Writes "trajectory,run,seed,naive_cost,predicted_cost,naive_reached,predicted_reached".
void WriteInterferenceRunsCsv(const InterferenceResult& result, std::ostream& out);
// A markdown table of the per-motion results with the paper's figures beside them.
void WriteInterferenceMarkdown(const InterferenceResult& result, const std::string& title,
                               std::ostream& out);
// An SVG bar chart: naive vs predicted mean cost per held-out motion, min-max whiskers.
void WriteInterferenceSvg(const InterferenceResult& result, const std::string& title,
                          std::ostream& out);

// Writes "trajectory,cup,class,mode,switch_step,first_task,arrived_task,arrival_step": one row per
// held-out motion and mode (current, predicted); switch_step is 1-based, -1 = never; first_task
// names the first winner, arrived_task the goal the robot is at after the last tick (none),
// arrival_step the first tick that ended at a goal (-1).
void WriteSwitchCsv(const SwitchResult& result, std::ostream& out);
// Writes "trajectory,mode,step,cost_<task>...,winner,interference_<task>...,p_<class>...": every
// task's plan cost and its interference term at every tick, and the class posterior the tick
// planned with (empty when not finite or not recorded).
void WriteSwitchStepsCsv(const SwitchResult& result, std::ostream& out);
// A markdown table: switch step per motion and mode, the ratio, and the paper's figures; then
// the robot's interference points at each goal inside each class's volume (goal_occupancy).
void WriteSwitchMarkdown(const SwitchResult& result, const std::string& title, std::ostream& out);
// An SVG line chart of the median cost per step of the person's cup and of the other cup, per
// mode (log scale), with the median switch steps marked.
void WriteSwitchSvg(const SwitchResult& result, const std::string& title, std::ostream& out);

}  // namespace foresight::experiment
