"""Ask a FlightMargin server to listen for a vehicle: ``connect_vehicle.py SERVER NAME URL``.

Used by docker-compose's simulated vehicle; the same as
``curl -X POST SERVER/api/vehicles/ID/connect -d '{"url": URL}'`` after looking up ID by name.
"""

from __future__ import annotations

import json
import os
import sys
import urllib.request


def main(server: str, name: str, url: str) -> int:
    headers = {"Content-Type": "application/json"}
    if token := os.environ.get("FLIGHTMARGIN_API_TOKEN"):
        headers["Authorization"] = f"Bearer {token}"
    listing = urllib.request.Request(f"{server}/api/vehicles", headers=headers)
    with urllib.request.urlopen(listing, timeout=10) as resp:
        vehicles = json.load(resp)
    matches = [v["id"] for v in vehicles if v["name"] == name]
    if not matches:
        print(f"connect_vehicle: no vehicle named {name!r} on {server}", file=sys.stderr)
        return 2
    req = urllib.request.Request(
        f"{server}/api/vehicles/{matches[0]}/connect",
        data=json.dumps({"url": url}).encode(),
        headers=headers,
        method="POST",
    )
    with urllib.request.urlopen(req, timeout=10) as resp:
        print(f"vehicle {name!r} (id {matches[0]}): {resp.status}, listening on {url}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 4:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(*sys.argv[1:]))
