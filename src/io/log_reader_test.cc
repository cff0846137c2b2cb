#include "io/log_reader.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "io/io_test_util.h"

namespace dgmap::io {
namespace {

using ::testing::HasSubstr;
using testing::ScratchDirectory;
using testing::WriteFile;

TEST(ReadLog, DispatchesOnTheExtension) {
  EXPECT_TRUE(IsBagPath("a/b/intel.bag"));
  EXPECT_TRUE(IsBagPath("INTEL.BAG"));
  EXPECT_FALSE(IsBagPath("intel.clf"));
  EXPECT_FALSE(IsBagPath("intel.bag.gz"));
  EXPECT_FALSE(IsBagPath("bag"));

  ScratchDirectory directory;
  const std::string flaser = "FLASER 3 1 2 3 0 0 0 0 0 0 1.5 host 1.5\n";
  for (const char* name : {"log.txt", "log.log", "log", "log.clf"}) {
    WriteFile(directory / name, flaser);
    EXPECT_EQ(ReadLog(directory / name).frames.size(), 1u) << name;
  }
  // A text log named .bag goes to the bag reader, which refuses it.
  WriteFile(directory / "text.bag", flaser);
  try {
    ReadLog(directory / "text.bag");
    ADD_FAILURE() << "no error";
  } catch (const InputError& error) {
    EXPECT_THAT(error.what(), HasSubstr((directory / "text.bag").string()));
  }
}

// Compiled only into builds without ROS (with it, bag_reader_test.cc covers bags).
#ifndef DGMAP_IO_HAS_BAG
TEST(ReadLog, BagsWithoutBagSupportSaySo) {
  ASSERT_FALSE(HasBagSupport());
  ScratchDirectory directory;
  WriteFile(directory / "log.bag", "");
  EXPECT_THAT([&] { ReadLog(directory / "log.bag"); },
              ::testing::ThrowsMessage<InputError>(HasSubstr("built without ROS bag support")));
}
#endif

TEST(ReadLog, PassesTheCarmenOptions) {
  ScratchDirectory directory;
  WriteFile(directory / "log.clf", "FLASER 3 1 2 3 0 0 0 0 0 0 1.5 host 1.5\n");
  LogReadOptions options;
  options.carmen.range_max = 12.0;
  EXPECT_EQ(ReadLog(directory / "log.clf", options).frames[0].scan.range_max, 12.0);
}

}  // namespace
}  // namespace dgmap::io
