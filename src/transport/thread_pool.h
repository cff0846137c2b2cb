#pragma once
// TEMPORARY shim until worker_server.cc is rebased (#16 owns it now).
#include "filter/thread_pool.h"
namespace dgmap::transport {
using filter::ThreadPool;
}
