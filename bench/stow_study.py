#!/usr/bin/env python3
"""Posts a directory of DICOM files to a ctaflow server by STOW-RS (300
files a request), queues an analysis of the study with defaults, and prints
the analysis id. Usage: stow_study.py DIR BASE_URL"""
import json
import os
import sys
import urllib.request

folder, base = sys.argv[1], sys.argv[2]
files = sorted(os.path.join(d, f) for d, _, fs in os.walk(folder) for f in fs)
if not files:
    sys.exit(f"no files under {folder}")
study = None
for i in range(0, len(files), 300):
    parts = [
        b"--b\r\nContent-Type: application/dicom\r\n\r\n" + open(f, "rb").read() + b"\r\n"
        for f in files[i : i + 300]
    ]
    req = urllib.request.Request(
        f"{base}/dicomweb/studies",
        b"".join(parts) + b"--b--\r\n",
        {"content-type": 'multipart/related; type="application/dicom"; boundary=b'},
    )
    out = json.load(urllib.request.urlopen(req))
    # The study's Retrieve URL (0008,1190): .../dicomweb/studies/<uid>.
    study = out["00081190"]["Value"][0].rsplit("/", 1)[-1]
req = urllib.request.Request(
    f"{base}/v1/studies/{study}/analyses", b"{}", {"content-type": "application/json"}
)
print(json.load(urllib.request.urlopen(req))["id"])
