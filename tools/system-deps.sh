#!/bin/sh
# Installs the Debian packages paintscan builds and tests with, when they are
# missing. Runs apt-get only as root; otherwise it names what is missing.
set -eu
PKGS="gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libelf-dev pkg-config \
doctest-dev mosquitto mosquitto-clients g++ make chromium openssl"
missing=""
for p in $PKGS; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "system-deps: installing$missing"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing
else
    echo "system-deps: missing Debian packages:$missing" >&2
    echo "system-deps: run 'sudo apt-get install$missing' and try again" >&2
    exit 1
fi
