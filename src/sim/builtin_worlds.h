#pragma once
// The worlds that ship with dgmap, each with a tour that closes loops and the laser that suits it.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "geometry/pose.h"
#include "sim/world.h"

namespace dgmap::sim {

struct BuiltinWorld {
  std::string name;
  std::string description;
  std::vector<Segment> walls;
  // A closed tour (it ends at its start) that passes every place it visits at least twice.
  std::vector<geometry::Point2> tour;
  std::string laser;     // the LaserPreset that suits the world's size
  std::string odometry;  // the OdometryPreset the world is meant to be driven with
};

// "arena": the paper's 12.85 × 9.15 m test arena with box obstacles, a figure-eight driven
// twice, seen by the paper's URG-04LX.
BuiltinWorld ArenaWorld();
// "office": a 40 × 30 m floor, a ring corridor with a middle corridor that makes two loops around
// two blocks of rooms, rooms with doors, clutter in the corridors; both loops driven twice, seen
// by an LMS200 (a 4 m URG would see little but parallel walls in its corridors).
BuiltinWorld OfficeWorld();

// "corridor": an 80 × 22 m floor, a ring of two 75 m corridors with few features and rooms off
// them whose doors repeat every 8 m, driven twice round with a look into two rooms, seen by a
// 0.5° LMS (360 beams) and recorded by an odometry whose heading drifts strongly: the case where
// wheel odometry leads a particle filter astray in long corridors.
BuiltinWorld CorridorWorld();

std::vector<std::string> BuiltinWorldNames();
std::optional<BuiltinWorld> FindBuiltinWorld(std::string_view name);

}  // namespace dgmap::sim
