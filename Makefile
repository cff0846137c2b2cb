# Top-level entry points. Each target installs missing Debian packages first (scripts/install-deps).
BUILD ?= build
JOBS ?= $(shell nproc)
# ROS tools and CMake's catkin lookup need Debian's python, not a pyenv one.
export PATH := /usr/bin:$(PATH)

.PHONY: all deps build demo test test-sanitize fuzz bench clean format

all: build

deps:
	scripts/install-deps

build: deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release
	cmake --build $(BUILD) -j $(JOBS)

demo: build
	scripts/demo $(BUILD)

test: build
	scripts/run-tests $(BUILD)

# ASan + UBSan and TSan trees (build-asan, build-tsan) and the tests that run under them.
test-sanitize: deps
	scripts/test-sanitize

# Each libFuzzer target for FUZZ_SECONDS (build-fuzz, Clang).
FUZZ_SECONDS ?= 600
fuzz:
	scripts/install-deps --fuzz
	scripts/fuzz $(FUZZ_SECONDS)

bench: build
	scripts/bench $(BUILD)

format:
	clang-format -i $$(git ls-files '*.h' '*.cc')

clean:
	rm -rf $(BUILD) build-asan build-tsan build-fuzz out
