#!/usr/bin/env bash
# The dashboard tests drive Debian's Chromium. Install it when we may (root, apt available);
# otherwise the browser tests skip and say why.
command -v chromium >/dev/null 2>&1 && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing Debian chromium for the browser tests" >&2
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1 \
    || echo "could not install chromium: browser tests will skip" >&2
else
  echo "chromium not installed and not root: browser tests will skip" >&2
fi
exit 0
