#!/usr/bin/env bash
# Refresh the vendored browser libraries in frontend/vendor/ from the npm registry.
# The dashboard is served as static files with no build step and no internet at run time, so the
# libraries are committed; this script is how they got there. Versions are pinned here and in
# frontend/vendor/README.md: change both together.
#   bash frontend/vendor.sh
set -euo pipefail
LEAFLET_VERSION=1.9.4
UPLOT_VERSION=1.6.32

here="$(cd "$(dirname "$0")" && pwd)"
vendor="$here/vendor"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

cd "$tmp"
npm pack --silent "leaflet@$LEAFLET_VERSION" "uplot@$UPLOT_VERSION" >/dev/null
mkdir leaflet uplot
tar xzf "leaflet-$LEAFLET_VERSION.tgz" -C leaflet
tar xzf "uplot-$UPLOT_VERSION.tgz" -C uplot

rm -rf "$vendor/leaflet" "$vendor/uplot"
mkdir -p "$vendor/leaflet/images" "$vendor/uplot"
cp leaflet/package/dist/leaflet-src.esm.js leaflet/package/dist/leaflet.css "$vendor/leaflet/"
cp leaflet/package/dist/images/*.png "$vendor/leaflet/images/"
cp leaflet/package/LICENSE "$vendor/leaflet/LICENSE"
cp uplot/package/dist/uPlot.esm.js uplot/package/dist/uPlot.min.css "$vendor/uplot/"
cp uplot/package/LICENSE "$vendor/uplot/LICENSE"
# The source map comment points at a file not vendored; drop it so devtools do not 404.
sed -i '/^\/\/# sourceMappingURL=/d' "$vendor/leaflet/leaflet-src.esm.js"
echo "vendored leaflet $LEAFLET_VERSION and uplot $UPLOT_VERSION into $vendor"
