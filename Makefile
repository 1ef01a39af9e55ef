# lancio — quick start: `make demo`, then `make test`. Both install what is missing first (make deps).
SHELL := /bin/bash
PRESET ?= default
BUILD := build/$(PRESET)
JOBS ?= $(shell nproc)

# Debian packages the build and the tests need. Keep in sync with README.md.
DEPS := g++ cmake ninja-build pkg-config make \
        libeigen3-dev libode-dev libgtest-dev libgmock-dev libbenchmark-dev \
        libcli11-dev libfmt-dev nlohmann-json3-dev libnlopt-cxx-dev libsodium-dev \
        user-mode-linux kmod can-utils iproute2 procps

.PHONY: all deps configure build test unit hil asan demo format format-check clean

all: build

# Installs the missing packages with apt-get; when not root, prints the exact command and stops.
deps:
	@missing=$$(for p in $(DEPS); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -z "$$missing" ]; then echo "deps: all $(words $(DEPS)) packages present"; exit 0; fi; \
	echo "deps: missing:" $$missing; \
	if [ "$$(id -u)" != 0 ]; then echo "deps: run as root:  sudo apt-get install -y" $$missing; exit 1; fi; \
	export DEBIAN_FRONTEND=noninteractive; \
	apt-get update -q && apt-get install -y -q --no-install-recommends $$missing

configure: deps
	cmake --preset $(PRESET)

build: configure
	cmake --build --preset $(PRESET) -j $(JOBS)

# Every test: unit tests and HIL tests (label hil, each run through hil/with-vcan).
test: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS)

unit: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS) -LE hil

hil: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS) -L hil

asan:
	$(MAKE) PRESET=asan unit

# The main job on the HIL simulator (for now: a scripted arm motion through the protocol, in lockstep).
demo: build
	hil/with-vcan $(BUILD)/hil/demo/lancio-hil-demo --sim $(BUILD)/hil/sim/lancio-sim

format:
	git ls-files '*.cpp' '*.hpp' | xargs clang-format -i

format-check:
	git ls-files '*.cpp' '*.hpp' | xargs clang-format --dry-run --Werror

clean:
	rm -rf build
