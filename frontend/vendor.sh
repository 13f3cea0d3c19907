#!/usr/bin/env bash
# Refresh the vendored browser libraries in frontend/vendor/ from the npm registry.
# The dashboard is served as static files with no build step and no internet at run time, so the
# libraries are committed; this script is how they got there. Versions are pinned here and in
# frontend/vendor/README.md: change both together.
#   bash frontend/vendor.sh
set -euo pipefail
LEAFLET_VERSION=1.9.4
UPLOT_VERSION=1.6.32
SWAGGER_UI_VERSION=5.36.0  # /docs (FastAPI's Swagger UI page, served from here, not a CDN)
REDOC_VERSION=2.5.2        # /redoc

here="$(cd "$(dirname "$0")" && pwd)"
vendor="$here/vendor"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

cd "$tmp"
npm pack --silent "leaflet@$LEAFLET_VERSION" "uplot@$UPLOT_VERSION" \
    "swagger-ui-dist@$SWAGGER_UI_VERSION" "redoc@$REDOC_VERSION" >/dev/null
mkdir leaflet uplot swagger redoc
tar xzf "leaflet-$LEAFLET_VERSION.tgz" -C leaflet
tar xzf "uplot-$UPLOT_VERSION.tgz" -C uplot
tar xzf "swagger-ui-dist-$SWAGGER_UI_VERSION.tgz" -C swagger
tar xzf "redoc-$REDOC_VERSION.tgz" -C redoc

rm -rf "$vendor/leaflet" "$vendor/uplot" "$vendor/swagger-ui" "$vendor/redoc"
mkdir -p "$vendor/leaflet/images" "$vendor/uplot" "$vendor/swagger-ui" "$vendor/redoc"
cp leaflet/package/dist/leaflet-src.esm.js leaflet/package/dist/leaflet.css "$vendor/leaflet/"
cp leaflet/package/dist/images/*.png "$vendor/leaflet/images/"
cp leaflet/package/LICENSE "$vendor/leaflet/LICENSE"
cp uplot/package/dist/uPlot.esm.js uplot/package/dist/uPlot.min.css "$vendor/uplot/"
cp uplot/package/LICENSE "$vendor/uplot/LICENSE"
cp swagger/package/swagger-ui-bundle.js swagger/package/swagger-ui.css \
    swagger/package/favicon-32x32.png "$vendor/swagger-ui/"
cp swagger/package/LICENSE "$vendor/swagger-ui/LICENSE"
cp redoc/package/bundles/redoc.standalone.js "$vendor/redoc/"
cp redoc/package/LICENSE "$vendor/redoc/LICENSE"
# Source map comments point at files not vendored; drop them so devtools do not 404.
for f in "$vendor/leaflet/leaflet-src.esm.js" "$vendor/swagger-ui/swagger-ui-bundle.js" \
    "$vendor/swagger-ui/swagger-ui.css" "$vendor/redoc/redoc.standalone.js"; do
    sed -i '/^\/\/# sourceMappingURL=/d; s|/\*# sourceMappingURL=[^*]*\*/||' "$f"
done
echo "vendored leaflet $LEAFLET_VERSION, uplot $UPLOT_VERSION, swagger-ui $SWAGGER_UI_VERSION and" \
    "redoc $REDOC_VERSION into $vendor"
