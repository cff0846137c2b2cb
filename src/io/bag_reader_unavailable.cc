// ReadBag for builds without Debian's ROS packages (see CMakeLists.txt).
#include "io/bag_reader.h"

namespace dgmap::io {

Log ReadBag(const std::filesystem::path& path, const BagOptions&, ReadReport*) {
  throw InputError(path.string() +
                   ": dgmap was built without ROS bag support (rosbag_storage, sensor_msgs, "
                   "nav_msgs or tf2_msgs not found at configure time)");
}

bool HasBagSupport() { return false; }

}  // namespace dgmap::io
