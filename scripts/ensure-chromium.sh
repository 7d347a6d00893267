#!/usr/bin/env bash
# Install Debian's Chromium for the browser tests when it is missing. Never fails the build:
# where it cannot be installed, the browser tests skip and say why.
set -u
if command -v chromium >/dev/null 2>&1; then
    exit 0
fi
if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "ensure-chromium: chromium missing and apt-get unavailable as root; browser tests will skip"
    exit 0
fi
echo "ensure-chromium: installing Debian's chromium for the browser tests"
export DEBIAN_FRONTEND=noninteractive
(apt-get update -qq && apt-get install -y -qq chromium) >/tmp/ensure-chromium.log 2>&1 \
    || echo "ensure-chromium: apt-get failed (see /tmp/ensure-chromium.log); browser tests will skip"
exit 0
