#!/usr/bin/env bash
# Install what the compose end-to-end test needs when it is missing: Debian's Docker engine
# (docker.io), docker-compose, and debootstrap (the test makes its base image with it where no
# registry of images is reachable). Never fails the build: where they cannot be installed, the
# test skips and says why. Starts nothing: the test starts dockerd itself when none runs, and
# stops the one it started.
set -u
have_compose() {
    command -v docker-compose >/dev/null 2>&1 || docker compose version >/dev/null 2>&1
}
if command -v dockerd >/dev/null 2>&1 && have_compose && command -v debootstrap >/dev/null 2>&1
then
    exit 0
fi
if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "ensure-docker: docker.io/docker-compose/debootstrap missing and apt-get unavailable" \
         "as root; the compose test will skip unless an engine runs"
    exit 0
fi
echo "ensure-docker: installing Debian's docker.io, docker-compose and debootstrap"
export DEBIAN_FRONTEND=noninteractive
# the packages' scripts would start the daemon: forbid that for the install (unless a policy is
# already there), so that nothing is left running that the test did not start
policy=/usr/sbin/policy-rc.d
ours=0
if [ ! -e "$policy" ]; then
    printf '#!/bin/sh\nexit 101\n' >"$policy" && chmod +x "$policy" && ours=1
fi
(apt-get update -qq && apt-get install -y -qq docker.io docker-compose debootstrap) \
    >/tmp/ensure-docker.log 2>&1 \
    || echo "ensure-docker: apt-get failed (see /tmp/ensure-docker.log); the compose test will skip"
if [ "$ours" = 1 ]; then
    rm -f "$policy"
fi
exit 0
