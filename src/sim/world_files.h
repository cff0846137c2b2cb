#pragma once
// Worlds and tours from a user's files. Every malformed input throws io::InputError naming the
// file, the line and the field.
//
// Polygon world file (text, metres, one shape per line, '#' starts a comment):
//   polygon  x1 y1 x2 y2 x3 y3 ...   a closed outline: the last point joins the first (≥ 3 points)
//   polyline x1 y1 x2 y2 ...         an open chain of walls (≥ 2 points)
//   box      xmin ymin xmax ymax     an axis-aligned rectangle
// Occupancy image (.png or .pgm, P2 or P5, 8 or 16 bit): one cell per pixel, `resolution` metres
// wide; pixels darker than mid-grey are occupied (transparent counts as free); the image's
// bottom-left corner is the world origin and its top row is the largest y.
// Waypoints file (text): one "x y" per line in metres, '#' comments; at least two.

#include <filesystem>
#include <memory>
#include <vector>

#include "geometry/pose.h"
#include "sim/world.h"

namespace dgmap::sim {

std::vector<Segment> ReadPolygonFile(const std::filesystem::path& path);
GridWorld ReadOccupancyImage(const std::filesystem::path& path, double resolution);
// An image by its extension (.png, .pgm), else a polygon file.
std::unique_ptr<World> ReadWorldFile(const std::filesystem::path& path, double resolution);

std::vector<geometry::Point2> ReadWaypoints(const std::filesystem::path& path);

}  // namespace dgmap::sim
