"""evo's APE and RPE statistics of two TUM files, as JSON on stdout.

Usage: evo_stats.py GROUND_TRUTH.tum ESTIMATE.tum

Runs the pinned evo's own command-line tools (from this interpreter's
virtualenv) as a user would: evo_ape (translation part, rotation angle) and
evo_rpe with --delta 1 in metres and in frames, each saved to a results zip
whose stats.json is read back. HOME is a temporary folder so evo's first-run
settings do not touch the user's; stdin is closed so no prompt can wait.
"""

import json
import os
import subprocess
import sys
import tempfile
import zipfile

ground_truth, estimate = sys.argv[1], sys.argv[2]
bin_dir = os.path.dirname(sys.executable)
runs = {
    "ape_translation_m": ["evo_ape", "--pose_relation", "trans_part"],
    "ape_rotation_deg": ["evo_ape", "--pose_relation", "angle_deg"],
    "rpe_per_m_translation_m": ["evo_rpe", "--delta", "1", "--delta_unit", "m", "--pose_relation", "trans_part"],
    "rpe_per_m_rotation_deg": ["evo_rpe", "--delta", "1", "--delta_unit", "m", "--pose_relation", "angle_deg"],
    "rpe_per_frame_translation_m": ["evo_rpe", "--delta", "1", "--delta_unit", "f", "--pose_relation", "trans_part"],
    "rpe_per_frame_rotation_deg": ["evo_rpe", "--delta", "1", "--delta_unit", "f", "--pose_relation", "angle_deg"],
}
out = {}
with tempfile.TemporaryDirectory() as home:
    env = dict(os.environ, HOME=home, MPLBACKEND="Agg")
    for name, (tool, *options) in runs.items():
        result = os.path.join(home, name + ".zip")
        cmd = [os.path.join(bin_dir, tool), "tum", ground_truth, estimate, *options,
               "--save_results", result, "--no_warnings", "--silent"]
        p = subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
        with zipfile.ZipFile(result) as z:
            stats = json.load(z.open("stats.json"))
            out[name] = dict(stats, count=int(len(__import__("numpy").load(z.open("error_array.npy")))))
print(json.dumps(out))
