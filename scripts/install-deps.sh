#!/usr/bin/env bash
# Installs the Debian packages headloc needs, only those that are missing. Idempotent; needs root
# (or sudo) only when something is missing.
set -euo pipefail

packages=(
  build-essential cmake pkg-config ccache   # ccache: scripts/build.sh uses it when present
  git clang-tidy   # scripts/clang-tidy.sh (the files changed against main; CI's Release pass)
  dpkg-dev         # dpkg-shlibdeps: the .deb's Depends (CPack; tests/package/deb_test.sh)
  libopencv-dev libeigen3-dev libceres-dev libboost-program-options-dev
  libopencv-contrib-dev  # opencv2/aruco.hpp: the hazard marker (lib/calib/marker.h)
  libyaml-cpp-dev libmosquitto-dev libmodbus-dev nlohmann-json3-dev libjpeg-dev
  libtinyobjloader-dev zlib1g-dev  # head meshes of the synthetic scenes (lib/testing)
  libdlib-dev      # trains the pose network (headloc-train-pose --regressor cnn; lib/pose pose_net_train.h)
  libsystemd-dev   # sd_notify: READY=1 and WATCHDOG=1 for the Type=notify unit
  libgtest-dev     # GoogleTest (no GoogleMock: nothing uses it)
  libbenchmark-dev # bench/ (HEADLOC_BUILD_BENCH, on in the Release pass)
  opencv-data      # the Haar cascade of the head benchmarks and `headloc locate --haar`
  mosquitto        # the broker the MQTT tests start on 127.0.0.1 (they subscribe with libmosquitto)
  mbpoll           # the Modbus client of tests/monitor/outputs_test.cc
  openssl          # the MQTT TLS tests make a throwaway CA and certificates
  chromium python3-websocket  # the setup page's browser test (tests/monitor/setup_browser_test.py)
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

echo "install-deps: installing ${missing[*]}"
sudo_cmd=()
if [ "$(id -u)" -ne 0 ]; then sudo_cmd=(sudo); fi
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -q
"${sudo_cmd[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
