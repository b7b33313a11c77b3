#!/usr/bin/env bash
# Refreshes the dashboard's vendored chart library (server/dashboard/vendor/echarts) from the npm
# registry at the pinned version, checking the tarball against the registry's integrity hash.
# Not part of any build: the files are committed, so the server builds and the page works with no
# network and no JavaScript toolchain. Run by hand when moving to a new version (and update the
# version and hash below and in server/dashboard/vendor/README.md).
set -euo pipefail
cd "$(dirname "$0")/.."

VERSION=6.1.0
INTEGRITY='sha512-q0yaFPggC9FUdsWH4blavRWFmxdrIodbkoKNAjJudAI6CA9gNPxHtV2RcZNEepZVlk4yvBYkOkbk6HIVpIyHZA=='

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
curl -fsSL "https://registry.npmjs.org/echarts/-/echarts-${VERSION}.tgz" -o "$work/echarts.tgz"
actual="sha512-$(openssl dgst -sha512 -binary "$work/echarts.tgz" | base64 -w0)"
if [[ "$actual" != "$INTEGRITY" ]]; then
    echo "echarts-${VERSION}.tgz does not match the pinned integrity hash" >&2
    exit 1
fi
tar xzf "$work/echarts.tgz" -C "$work"
dest=server/dashboard/vendor/echarts
rm -rf "$dest"
mkdir -p "$dest"
cp "$work/package/dist/echarts.min.js" "$work/package/LICENSE" "$work/package/NOTICE" "$dest/"
cp -r "$work/package/licenses" "$dest/"
sha256sum "$dest/echarts.min.js"
