#!/usr/bin/env bash
# Installs the Debian packages headloc needs, only those that are missing. Idempotent; needs root
# (or sudo) only when something is missing.
set -euo pipefail

packages=(
  build-essential cmake pkg-config git ccache
  libopencv-dev opencv-data libeigen3-dev libceres-dev libboost-program-options-dev
  libgtest-dev libgmock-dev libbenchmark-dev libv4l-dev libyaml-cpp-dev
  libmosquitto-dev mosquitto mosquitto-clients libmodbus-dev mbpoll
  nlohmann-json3-dev libjpeg-dev
  libtinyobjloader-dev zlib1g-dev  # head meshes of the synthetic scenes (lib/testing)
  openssl  # the MQTT TLS tests make a throwaway CA and certificates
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
