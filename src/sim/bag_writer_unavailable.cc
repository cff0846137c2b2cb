// The bag writer of a dgmap built without Debian's ROS 1 packages.

#include <stdexcept>

#include "sim/bag_writer.h"

namespace dgmap::sim::bag {

bool BagWritingAvailable() { return false; }

void WriteBagFile(const std::string& path, const Contents&) {
  throw std::runtime_error(path +
                           ": cannot write a ROS bag: dgmap was built without ROS bag support "
                           "(install librosbag-storage-dev and reconfigure)");
}

}  // namespace dgmap::sim::bag
