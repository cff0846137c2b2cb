#include "sim/builtin_worlds.h"

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <iterator>
#include <utility>

namespace dgmap::sim {
namespace {

using geometry::Point2;

constexpr double kDoorWidth = 1.0;

// Walls, doors and furniture in plan coordinates (metres).
class FloorPlan {
 public:
  // A wall along y from x0 to x1, with door openings centred at the given x.
  void HorizontalWall(double y, double x0, double x1, std::initializer_list<double> doors = {}) {
    for (const auto& [from, to] : Pieces(x0, x1, doors)) segments_.push_back({{from, y}, {to, y}});
  }
  // A wall along x from y0 to y1, with door openings centred at the given y.
  void VerticalWall(double x, double y0, double y1, std::initializer_list<double> doors = {}) {
    for (const auto& [from, to] : Pieces(y0, y1, doors)) segments_.push_back({{x, from}, {x, to}});
  }
  void Box(double x0, double y0, double x1, double y1) {
    Polygon({{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}});
  }
  // A box of length × width turned by `angle` about its centre: furniture that is not square
  // to the walls gives the scan matcher corners at other angles.
  void RotatedBox(Point2 centre, double length, double width, double angle) {
    const geometry::Pose2 frame{centre.x, centre.y, angle};
    const double hl = 0.5 * length;
    const double hw = 0.5 * width;
    Polygon({geometry::Transform(frame, {-hl, -hw}), geometry::Transform(frame, {hl, -hw}),
             geometry::Transform(frame, {hl, hw}), geometry::Transform(frame, {-hl, hw})});
  }
  std::vector<Segment> Take() { return std::move(segments_); }

 private:
  void Polygon(std::initializer_list<Point2> corners) {
    const Point2* previous = std::prev(corners.end());
    for (const Point2& corner : corners) {
      segments_.push_back({*previous, corner});
      previous = &corner;
    }
  }
  static std::vector<std::pair<double, double>> Pieces(double from, double to,
                                                       std::initializer_list<double> doors) {
    std::vector<double> centres(doors);
    std::sort(centres.begin(), centres.end());
    std::vector<std::pair<double, double>> pieces;
    double start = from;
    for (const double centre : centres) {
      pieces.emplace_back(start, centre - 0.5 * kDoorWidth);
      start = centre + 0.5 * kDoorWidth;
    }
    pieces.emplace_back(start, to);
    return pieces;
  }

  std::vector<Segment> segments_;
};

std::vector<Point2> Twice(std::vector<Point2> lap) {
  std::vector<Point2> tour = lap;
  tour.insert(tour.end(), lap.begin() + 1, lap.end());
  return tour;
}

}  // namespace

BuiltinWorld ArenaWorld() {
  FloorPlan plan;
  // The paper's arena (Fig. 10a): 12.85 × 9.15 m.
  plan.HorizontalWall(0.0, 0.0, 12.85);
  plan.HorizontalWall(9.15, 0.0, 12.85);
  plan.VerticalWall(0.0, 0.0, 9.15);
  plan.VerticalWall(12.85, 0.0, 9.15);
  // Two large boxes the figure-eight goes around.
  plan.Box(2.7, 3.6, 4.3, 5.6);
  plan.Box(8.55, 3.6, 10.15, 5.6);
  // Smaller obstacles near the walls, so a 4 m laser always sees a corner.
  plan.Box(6.2, 0.0, 6.65, 0.6);
  plan.Box(6.2, 8.55, 6.65, 9.15);
  plan.Box(11.9, 0.0, 12.85, 0.5);
  plan.RotatedBox({11.7, 8.1}, 0.6, 0.6, 0.5);
  plan.RotatedBox({1.0, 8.2}, 0.8, 0.4, -0.4);
  plan.RotatedBox({1.0, 0.9}, 0.6, 0.6, 0.3);

  // A figure-eight through the centre: clockwise around the left box, anticlockwise around the
  // right one, crossing in the middle; driven twice.
  const Point2 centre{6.425, 4.575};
  const std::vector<Point2> lap{centre,      {5.4, 2.3},   {3.5, 1.6},   {1.6, 2.4},   {1.3, 4.6},
                                {1.6, 6.8},  {3.5, 7.5},   {5.4, 6.8},   centre,       {7.45, 2.3},
                                {9.35, 1.6}, {11.25, 2.4}, {11.55, 4.6}, {11.25, 6.8}, {9.35, 7.5},
                                {7.45, 6.8}, centre};
  return {"arena", "the paper's 12.85 x 9.15 m arena with box obstacles", plan.Take(), Twice(lap),
          "urg04lx", "default"};
}

BuiltinWorld OfficeWorld() {
  FloorPlan plan;
  // Outer walls: 40 × 30 m.
  plan.HorizontalWall(0.0, 0.0, 40.0);
  plan.HorizontalWall(30.0, 0.0, 40.0);
  plan.VerticalWall(0.0, 0.0, 30.0);
  plan.VerticalWall(40.0, 0.0, 30.0);
  // South rooms (y 0–6) and north rooms (y 24–30), with doors onto the ring corridor.
  plan.HorizontalWall(6.0, 0.0, 40.0, {3.0, 14.5, 24.0, 36.5});
  for (const double x : {10.0, 20.0, 30.0}) plan.VerticalWall(x, 0.0, 6.0);
  plan.HorizontalWall(24.0, 0.0, 40.0, {5.5, 11.0, 19.0, 27.5, 35.0});
  for (const double x : {8.0, 16.0, 24.0, 32.0}) plan.VerticalWall(x, 24.0, 30.0);
  // The ring corridor (2.5 m wide) runs round two blocks of four rooms each, and a middle corridor
  // (x 18.75–21.25) separates them: two loops.
  // Block A: x 2.5–18.75, y 8.5–21.5.
  plan.HorizontalWall(8.5, 2.5, 18.75, {6.5});
  plan.HorizontalWall(21.5, 2.5, 18.75, {15.0});
  plan.VerticalWall(2.5, 8.5, 21.5, {18.5});
  plan.VerticalWall(18.75, 8.5, 21.5, {11.5});
  plan.VerticalWall(10.6, 8.5, 21.5, {12.0, 18.0});
  plan.HorizontalWall(15.0, 2.5, 18.75, {6.5, 14.5});
  // Block B: x 21.25–37.5, y 8.5–21.5.
  plan.HorizontalWall(8.5, 21.25, 37.5, {33.0});
  plan.HorizontalWall(21.5, 21.25, 37.5, {25.0});
  plan.VerticalWall(21.25, 8.5, 21.5, {12.0});
  plan.VerticalWall(37.5, 8.5, 21.5, {18.0});
  plan.VerticalWall(29.4, 8.5, 21.5, {11.5, 19.0});
  plan.HorizontalWall(15.0, 21.25, 37.5, {25.5, 34.0});

  // Clutter along the corridors (pillars, cabinets, a bench) at irregular spacing: without it a
  // long straight corridor looks the same at every point along it and scan matching slides.
  // South corridor (y 6–8.5).
  plan.Box(4.6, 6.0, 5.8, 6.35);
  plan.Box(8.0, 6.0, 8.4, 6.4);
  plan.Box(17.0, 6.0, 17.4, 6.4);
  plan.Box(27.0, 6.0, 27.6, 6.35);
  plan.Box(31.5, 6.0, 31.9, 6.4);
  plan.Box(11.5, 8.1, 12.1, 8.5);
  plan.Box(25.5, 8.1, 26.1, 8.5);
  plan.Box(35.0, 8.1, 35.6, 8.5);
  // North corridor (y 21.5–24).
  for (const double x : {3.0, 8.8, 14.0, 23.0, 31.0}) plan.Box(x, 23.6, x + 0.4, 24.0);
  for (const double x : {6.0, 12.5, 29.0, 34.0}) plan.Box(x, 21.5, x + 0.6, 21.9);
  // West corridor (x 0–2.5) and east corridor (x 37.5–40).
  plan.Box(0.0, 10.0, 0.4, 10.5);
  plan.Box(0.0, 14.5, 0.4, 15.0);
  plan.Box(0.0, 19.0, 0.4, 19.6);
  plan.Box(2.1, 12.0, 2.5, 12.6);
  plan.Box(2.1, 16.0, 2.5, 16.4);
  plan.Box(39.6, 11.0, 40.0, 11.5);
  plan.Box(39.6, 16.5, 40.0, 17.1);
  plan.Box(39.6, 20.0, 40.0, 20.4);
  plan.Box(37.5, 10.0, 37.9, 10.6);
  plan.Box(37.5, 14.0, 37.9, 14.4);
  // Middle corridor (x 18.75–21.25).
  plan.Box(18.35, 14.5, 18.75, 15.0);
  plan.Box(18.35, 19.0, 18.75, 19.4);
  plan.Box(21.25, 16.0, 21.65, 16.6);
  plan.Box(21.25, 20.0, 21.65, 20.4);
  // Plant pots in the ring's outer corners.
  for (const Point2 corner :
       {Point2{0.45, 6.45}, Point2{39.55, 6.45}, Point2{0.45, 23.55}, Point2{39.55, 23.55}}) {
    plan.RotatedBox(corner, 0.5, 0.5, 0.785);
  }
  // Tables in the rooms, seen through the doors.
  plan.Box(4.5, 10.5, 5.7, 11.3);
  plan.Box(6.0, 17.5, 7.2, 18.3);
  plan.Box(13.0, 18.0, 14.6, 18.8);
  plan.Box(14.0, 10.5, 15.2, 11.5);
  plan.Box(24.0, 10.5, 25.2, 11.3);
  plan.Box(33.0, 11.0, 34.2, 11.8);
  plan.Box(25.5, 18.0, 26.7, 18.8);
  plan.Box(33.5, 17.5, 34.7, 18.5);
  plan.RotatedBox({4.0, 27.0}, 1.2, 0.8, 0.3);
  plan.RotatedBox({12.0, 27.5}, 1.4, 0.7, -0.4);
  plan.RotatedBox({20.0, 27.0}, 1.0, 1.0, 0.7);
  plan.RotatedBox({28.0, 27.5}, 1.6, 0.8, 0.2);
  plan.RotatedBox({36.0, 27.0}, 1.2, 0.6, -0.6);
  plan.RotatedBox({5.0, 3.0}, 1.4, 0.8, 0.5);
  plan.RotatedBox({15.0, 3.0}, 1.2, 0.8, -0.3);
  plan.RotatedBox({25.0, 3.0}, 1.0, 1.0, 0.2);
  plan.RotatedBox({35.0, 3.0}, 1.6, 0.7, -0.5);

  // Along the corridors' centre lines: up the middle corridor and anticlockwise round block A,
  // up the middle corridor again and clockwise round block B; the lap driven twice. Every place is
  // passed at least twice in the same direction, the middle corridor four times.
  const Point2 start{20.0, 7.25};
  const std::vector<Point2> lap{start,         {20.0, 22.75},  {1.25, 22.75}, {1.25, 7.25}, start,
                                {20.0, 22.75}, {38.75, 22.75}, {38.75, 7.25}, start};
  return {"office", "a 40 x 30 m office floor: two loops of corridors around rooms", plan.Take(),
          Twice(lap), "lms200", "default"};
}

BuiltinWorld CorridorWorld() {
  FloorPlan plan;
  // Outer walls: 80 × 22 m.
  plan.HorizontalWall(0.0, 0.0, 80.0);
  plan.HorizontalWall(22.0, 0.0, 80.0);
  plan.VerticalWall(0.0, 0.0, 22.0);
  plan.VerticalWall(80.0, 0.0, 22.0);
  // South rooms (y 0–6) and north rooms (y 16–22), 8 m wide, one door each (at the room's middle,
  // so that the doors repeat every 8 m and look alike).
  plan.HorizontalWall(6.0, 0.0, 80.0, {4, 12, 20, 28, 36, 44, 52, 60, 68, 76});
  plan.HorizontalWall(16.0, 0.0, 80.0, {4, 12, 20, 28, 36, 44, 52, 60, 68, 76});
  for (double x = 8.0; x < 80.0; x += 8.0) {
    plan.VerticalWall(x, 0.0, 6.0);
    plan.VerticalWall(x, 16.0, 22.0);
  }
  // Two 75 m corridors (y 6–8.5 and 13.5–16) along a middle block of rooms (y 8.5–13.5, x 2.5–77.5),
  // joined at both ends (x 0–2.5 and 77.5–80): one long ring. The middle block has few doors.
  plan.HorizontalWall(8.5, 2.5, 77.5, {25.0, 55.0});
  plan.HorizontalWall(13.5, 2.5, 77.5, {45.0});
  plan.VerticalWall(2.5, 8.5, 13.5);
  plan.VerticalWall(77.5, 8.5, 13.5);
  for (const double x : {20.0, 40.0, 60.0}) plan.VerticalWall(x, 8.5, 13.5);
  // Little along the corridors: a pillar, a cabinet and a bench in each, far apart.
  plan.Box(17.0, 6.0, 17.4, 6.4);
  plan.Box(46.0, 8.1, 47.2, 8.5);
  plan.Box(63.0, 6.0, 63.5, 6.3);
  plan.Box(31.0, 15.6, 31.4, 16.0);
  plan.Box(50.0, 13.5, 51.5, 13.85);
  plan.Box(70.0, 15.6, 70.4, 16.0);
  // A table in some rooms, seen through the doors.
  plan.RotatedBox({12.0, 3.0}, 1.4, 0.8, 0.4);
  plan.RotatedBox({38.5, 2.0}, 1.2, 1.0, -0.3);
  plan.RotatedBox({60.0, 3.5}, 1.6, 0.7, 0.2);
  plan.RotatedBox({20.0, 19.0}, 1.2, 0.8, -0.5);
  plan.RotatedBox({54.5, 19.8}, 1.0, 1.0, 0.6);
  plan.Box(30.0, 10.0, 31.5, 11.0);

  // East along the south corridor with a look into one room, north, west along the north corridor
  // with a look into another, south: round the ring; the lap driven twice.
  const Point2 start{1.25, 7.25};
  const std::vector<Point2> lap{start,         {36.0, 7.25},  {36.0, 3.0},   {36.0, 7.25},
                                {78.75, 7.25}, {78.75, 14.75}, {52.0, 14.75}, {52.0, 19.0},
                                {52.0, 14.75}, {1.25, 14.75},  start};
  return {"corridor",
          "an 80 x 22 m office floor: a ring of two 75 m corridors with rooms off them",
          plan.Take(),
          Twice(lap),
          "lms360",
          "heading-drift"};
}

std::vector<std::string> BuiltinWorldNames() { return {"arena", "office", "corridor"}; }

std::optional<BuiltinWorld> FindBuiltinWorld(std::string_view name) {
  if (name == "arena") return ArenaWorld();
  if (name == "office") return OfficeWorld();
  if (name == "corridor") return CorridorWorld();
  return std::nullopt;
}

}  // namespace dgmap::sim
