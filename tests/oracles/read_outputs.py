#!/usr/bin/env python3
"""Opens every file amg wrote with readers amg did not write: Pillow for images, NumPy
for .npy. For each path on the command line prints one JSON line with what the reader
saw; for an 8-bit grey image also writes its pixels, row 0 first, to PATH.raw so the
Rust test compares them byte for byte. Exits non-zero if any file does not open.
"""
import json
import sys

import numpy as np
from PIL import Image

ok = True
for path in sys.argv[1:]:
    try:
        if path.endswith(".npy"):
            a = np.load(path, allow_pickle=False)
            info = {"path": path, "reader": "numpy", "dtype": str(a.dtype), "shape": list(a.shape),
                    "finite_sum": float(np.nansum(np.where(np.isfinite(a), a, 0.0)))}
        else:
            with Image.open(path) as im:
                im.load()
                info = {"path": path, "reader": "pillow", "format": im.format, "mode": im.mode,
                        "size": list(im.size)}
                if im.mode == "L":
                    with open(path + ".raw", "wb") as f:
                        f.write(im.tobytes())
    except Exception as e:  # noqa: BLE001 - every failure is reported by name
        ok = False
        info = {"path": path, "error": f"{type(e).__name__}: {e}"}
    print(json.dumps(info), flush=True)
sys.exit(0 if ok else 1)
