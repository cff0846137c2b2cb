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
  std::string laser;  // the LaserPreset that suits the world's size
};

// "arena": the paper's 12.85 × 9.15 m test arena with box obstacles, a figure-eight driven
// twice, seen by the paper's URG-04LX.
BuiltinWorld ArenaWorld();
// "office": a 40 × 30 m floor, a ring corridor with a middle corridor that makes two loops around
// two blocks of rooms, rooms with doors, clutter in the corridors; both loops driven twice, seen
// by an LMS200 (a 4 m URG would see little but parallel walls in its corridors).
BuiltinWorld OfficeWorld();

std::vector<std::string> BuiltinWorldNames();
std::optional<BuiltinWorld> FindBuiltinWorld(std::string_view name);

}  // namespace dgmap::sim
