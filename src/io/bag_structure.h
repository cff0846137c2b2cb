#pragma once
// A check of a ROS 1 bag's record structure before rosbag_storage reads it.

#include <filesystem>

namespace dgmap::io {

// rosbag_storage parses the records inside a decompressed chunk without bounds checks: a damaged
// length field or index offset there makes it read past its buffer, which crashes the program
// instead of throwing. This walks what rosbag will walk when it opens a bag of format 2.0 and reads
// its messages (the bag header, the connection and chunk-info records at index_pos, each chunk
// they name, decompressed, and the index records after it) and checks that every record lies
// inside its chunk and every index entry points at a message record. Throws InputError naming the
// file, the byte position and what is wrong. Other formats (1.2) are left to rosbag.
void CheckBagStructure(const std::filesystem::path& path);

}  // namespace dgmap::io
