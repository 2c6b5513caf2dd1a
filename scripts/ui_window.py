"""The add-on in a real Blender window: Debian's Blender 4.3 under Xvfb.

    python scripts/ui_window.py OUT_DIR [--docs]

Needs the root that ``scripts/ui_env.sh`` builds (.ui-root/, as root: chroot).
Installs this checkout there as an extension (the manifest's cp311 wheel list left
out: Debian's Blender runs Python 3.13, with Debian's numpy and the cp313 xatlas and
embreex wheels), opens the Cornell box in a window and, with real X input
(xdotool), goes through a user's steps: the panel drawn, Bake clicked, the
progress shown, Esc, a whole bake, Live, Baked, Clear. Each step is screenshot
(``import -window root``) and checked: the panel's labels read back from the
screenshot (tesseract), the window's reports (tests/ui/drive.py) without errors,
no Python traceback in Blender's output, the 3D view changing between live and
baked lighting (ImageMagick RMSE of its rectangle). Writes OUT_DIR/results.json
and the screenshots (``--docs``: small copies into docs/ui/). Exit code 0 when
every check passed.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXT = "root/.config/blender/4.3/extensions/user_default/shadow_maps"
WORK = "tmp/ui"
DISPLAY = ":99"
SCREEN = (1600, 1000)
#: Labels the panel must show, closed sub-panels included (read by OCR).
PANEL_LABELS = ("Shadow Maps", "Texel Size", "Maps", "Bake Shadow Maps", "Faces", "Light",
                "Indirect", "Farm", "Files", "Baked", "Live", "Clear", "texels")
#: Relative RMSE of the 3D view between live and baked lighting, at least / at most
#: (measured: live to baked 0.089; the same lighting again 0.004-0.012, Eevee's
#: viewport samples still accumulating).
CHANGED, SAME = 0.03, 0.02
#: The Properties region's redraw with the panel open on a 100k-triangle scene, ms.
REDRAW_MS = 5.0


class UI:
    def __init__(self, root, out):
        self.root, self.out = root, out
        self.work = os.path.join(root, WORK)
        self.checks, self.shots = [], []
        self.commands = 0

    # ------------------------------------------------------------ plumbing
    def chroot(self, *args, env=(), check=True, **kw):
        cmd = ["chroot", self.root, "env", f"DISPLAY={DISPLAY}", "HOME=/root", *env, *args]
        return subprocess.run(cmd, check=check, capture_output=True, text=True, **kw)

    def check(self, name, ok, detail=""):
        self.checks.append(dict(check=name, ok=bool(ok), detail=str(detail)[:2000]))
        print(f"ui_window: {'ok  ' if ok else 'FAIL'} {name} {detail if not ok else ''}",
              flush=True)
        return ok

    def state(self):
        try:
            with open(os.path.join(self.work, "state.json")) as fh:
                return json.load(fh)
        except (OSError, ValueError):
            return None

    def wait(self, what, test, timeout=120.0):
        t0 = time.time()
        while time.time() - t0 < timeout:
            st = self.state()
            if st is not None and test(st):
                return st
            time.sleep(0.25)
        self.check(f"wait: {what}", False, f"not within {timeout:.0f} s: {self.state()}")
        return self.state()

    def send(self, **command):
        with open(os.path.join(self.work, "commands"), "a") as fh:
            fh.write(json.dumps(command) + "\n")
        self.commands += 1
        n = self.commands
        return self.wait(f"command {command}", lambda s: s.get("commands_done", 0) >= n)

    def shot(self, name):
        time.sleep(1.0)                    # a redraw or two
        self.chroot("import", "-window", "root", f"/{WORK}/{name}.png")
        path = os.path.join(self.work, f"{name}.png")
        self.shots.append(path)
        return path

    def crop(self, src, rect, dst, scale=1):
        x, y, w, h = rect
        args = ["convert", "/" + os.path.relpath(src, self.root), "-crop", f"{w}x{h}+{x}+{y}",
                "+repage"]
        if scale != 1:
            args += ["-resize", f"{100 * scale}%"]
        self.chroot(*args, "/" + os.path.relpath(dst, self.root))
        return dst

    def words(self, shot, area="PROPERTIES"):
        """[(text, x, y)] of the words OCR reads in an area (screen pixel centres)."""
        rect = self.state()["areas"][area]
        crop = self.crop(shot, rect, os.path.join(self.work, "ocr.png"), scale=2)
        out = self.chroot("tesseract", "/" + os.path.relpath(crop, self.root), "-", "tsv",
                          check=False).stdout
        words = []
        for line in out.splitlines()[1:]:
            f = line.split("\t")
            if len(f) == 12 and f[11].strip():
                left, top, w, h = map(int, f[6:10])
                words.append((f[11].strip(), rect[0] + (left + w / 2) / 2,
                              rect[1] + (top + h / 2) / 2))
        return words

    def text(self, words):
        return " ".join(w for w, _, _ in words)

    def click(self, words, label):
        """Click the first OCR'd occurrence of ``label`` (one or more words)."""
        parts = label.split()
        for i in range(len(words) - len(parts) + 1):
            if all(words[i + k][0].strip(".,:;|") == parts[k] for k in range(len(parts))):
                _, x, y = words[i]
                # move first, let Blender see the button under the pointer, then click
                self.chroot("xdotool", "mousemove", str(int(x) - 20), str(int(y)), "sleep",
                            "0.3", "mousemove", str(int(x)), str(int(y)), "sleep", "0.5",
                            "click", "1")
                return True
        self.check(f"button '{label}' found on screen", False, self.text(words))
        return False

    def rmse(self, a, b, area="VIEW_3D"):
        """Relative RMSE (0-1) of the area's rectangle between two screenshots."""
        rect = self.state()["areas"][area]
        ca = self.crop(a, rect, os.path.join(self.work, "a.png"))
        cb = self.crop(b, rect, os.path.join(self.work, "b.png"))
        out = self.chroot("compare", "-metric", "RMSE", "/" + os.path.relpath(ca, self.root),
                          "/" + os.path.relpath(cb, self.root), "null:", check=False)
        match = re.search(r"\(([0-9.eE+-]+)\)", out.stderr + out.stdout)
        return float(match.group(1)) if match else float("nan")

    # ------------------------------------------------------------ set-up
    def install(self):
        """The checkout as the user_default extension (no wheel list) and at /opt."""
        for dest in (os.path.join(self.root, EXT), os.path.join(self.root, "opt/shadow_maps")):
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(
                ".git", ".venv*", ".ui-root", "__pycache__", "*.blend1", "out", "dist",
                "wheels", "docs", "bench", ".pytest_cache", ".hypothesis"))
        manifest = os.path.join(self.root, EXT, "blender_manifest.toml")
        text = open(manifest).read()
        text = re.sub(r"\nwheels = \[.*?\n\]\n", "\n", text, flags=re.S)
        open(manifest, "w").write(text)
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)

    def start(self):
        self.chroot("blender", "-b", "--factory-startup", "--python",
                    "/opt/shadow_maps/tests/ui/drive.py", "--", "build", f"/{WORK}/cornell.blend",
                    timeout=300)
        base = ["chroot", self.root, "env", f"DISPLAY={DISPLAY}", "HOME=/root"]
        self.xvfb = subprocess.Popen(
            base + ["Xvfb", DISPLAY, "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24",
                    "-nolisten", "tcp"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(2.0)
        self.log = open(os.path.join(self.work, "blender.log"), "w")
        self.blender = subprocess.Popen(
            base + ["blender", f"/{WORK}/cornell.blend", "--python",
                    "/opt/shadow_maps/tests/ui/drive.py", "--", "drive", f"/{WORK}"],
            stdout=self.log, stderr=subprocess.STDOUT)

    def stop(self):
        if getattr(self, "blender", None) is not None and self.blender.poll() is None:
            try:
                self.send(do="quit")
            finally:
                try:
                    self.blender.wait(20)
                except subprocess.TimeoutExpired:
                    self.blender.kill()
        if getattr(self, "xvfb", None) is not None:
            self.xvfb.terminate()
            self.xvfb.wait(10)

    # ------------------------------------------------------------ the steps
    def steps(self):
        st = self.wait("Blender up, the panel's figures computed",
                       lambda s: s["panel"].get("stable"), timeout=240)
        self.send(do="scroll_bottom")
        panel = self.shot("01_panel")
        words = self.words(panel)
        text = self.text(words)
        missing = [lab for lab in PANEL_LABELS if lab not in text]
        self.check("panel labels on screen", not missing, f"missing {missing}: {text}")

        # a slow bake (2 mm) started from the button, its progress, then Esc during
        # the direct pass: it cancels, the scene as it was
        self.send(do="set", values=dict(texel_size=0.002))
        self.wait("estimate of the new texel size", lambda s: s["panel"].get("stable"))
        words = self.words(self.shot("02_before_bake"))
        if self.click(words, "Bake Shadow Maps"):
            st = self.wait("direct pass running", lambda s: s["progress"]["running"]
                           and s["progress"]["phase"] == 'DIRECT' and s["progress"]["done"] > 0,
                           timeout=120)
            progress = self.shot("02_progress")
            phase = self.state()["progress"]["phase"]
            self.chroot("xdotool", "key", "Escape")
            st = self.wait("Esc ends the bake", lambda s: not s["progress"]["running"])
            self.shot("03_cancelled")
            words = self.words(progress)
            self.check("progress bar shown", "Esc" in self.text(words) and
                       "texels" in self.text(words), self.text(words))
            self.check("Esc during the direct pass leaves no bake",
                       phase == 'DIRECT' and st["has_bake"] == 0, (phase, st))

        # the whole bake at 5 cm
        self.send(do="set", values=dict(texel_size=0.05))
        self.wait("estimate of 5 cm", lambda s: s["panel"].get("stable"))
        live_before = self.shot("04_live_before")
        words = self.words(live_before)
        if self.click(words, "Bake Shadow Maps"):
            self.wait("bake running", lambda s: s["progress"]["running"], timeout=60)
            st = self.wait("bake done", lambda s: not s["progress"]["running"], timeout=600)
            baked = self.shot("05_baked")
            text = self.text(self.words(baked))
            self.check("every object baked and shown", st["has_bake"] == st["meshes"] and
                       st["is_baked"] == st["meshes"], st)
            self.check("last bake line", "Last bake" in text, text)
            self.check("viewport changed from live to baked",
                       self.rmse(live_before, baked) > CHANGED, self.rmse(live_before, baked))
            self.check("Automatic chose radiance maps (untextured)",
                       st["last_bake_map_mode"] == 'RADIANCE', st)
            if self.click(self.words(baked), "Live"):
                st = self.wait("live lighting", lambda s: s["is_baked"] == 0)
                live = self.shot("06_live")
                self.check("Live: the view as before the bake",
                           self.rmse(live_before, live) < SAME, self.rmse(live_before, live))
                if self.click(self.words(live), "Baked"):
                    st = self.wait("baked lighting", lambda s: s["is_baked"] == s["meshes"])
                    again = self.shot("07_baked_again")
                    self.check("Baked: the baked view again", self.rmse(baked, again) < SAME,
                               self.rmse(baked, again))
                    if self.click(self.words(again), "Clear"):
                        st = self.wait("cleared", lambda s: s["has_bake"] == 0)
                        cleared = self.shot("08_cleared")
                        self.check("Clear: live view, no bake left",
                                   self.rmse(live_before, cleared) < SAME,
                                   self.rmse(live_before, cleared))
        # the panel's redraw (Blender's redraw timer, the whole Properties region):
        # the Cornell box, then with a 100k-triangle plane added
        self.send(do="redraw_ms", label="cornell")
        self.send(do="add_grid", n=224)
        self.wait("estimate with the big plane", lambda s: s["panel"].get("stable"))
        st = self.send(do="redraw_ms", label="cornell + 100k triangles")
        ms = st.get("redraw_ms", {})
        self.shot("09_big_scene")
        self.check("redraw under 5 ms with 100k triangles",
                   ms.get("cornell + 100k triangles", 1e9) < REDRAW_MS, ms)
        st = self.state() or {}
        self.check("no Python error in the window", not st.get("errors"), st.get("errors"))
        bad = [r for r in st.get("reports", []) if "Error" in r or "Traceback" in r]
        self.check("no error in the window's reports", not bad, bad)
        return st


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--docs", action="store_true", help="small copies into docs/ui/")
    args = parser.parse_args(argv)
    root = subprocess.run(["bash", os.path.join(ROOT, "scripts", "ui_env.sh")], check=True,
                          capture_output=True, text=True).stdout.strip().splitlines()[-1]
    ui = UI(root, args.out)
    ui.install()
    t0 = time.time()
    try:
        ui.start()
        state = ui.steps()
    except Exception as error:              # a failed step is a failed check, not a crash
        ui.check("driver", False, repr(error))
        state = ui.state()
    finally:
        ui.stop()
    log = open(os.path.join(ui.work, "blender.log")).read() if os.path.exists(
        os.path.join(ui.work, "blender.log")) else ""
    ui.check("no Python traceback in Blender's output", "Traceback" not in log,
             log[-2000:])
    os.makedirs(args.out, exist_ok=True)
    docs = os.path.join(ROOT, "docs", "ui")
    for shot in ui.shots:
        shutil.copy(shot, args.out)
        name = os.path.basename(shot)
        if args.docs:
            os.makedirs(docs, exist_ok=True)
            ui.chroot("convert", "/" + os.path.relpath(shot, root), "-resize", "50%",
                      "+dither", "-colors", "128", "PNG8:/" + WORK + "/small.png")
            shutil.copy(os.path.join(ui.work, "small.png"), os.path.join(docs, name))
        view = (state or {}).get("areas", {}).get("VIEW_3D")
        if args.docs and view and name in ("04_live_before.png", "05_baked.png"):
            x, y, w, h = view                  # the camera's frame, at the view's centre
            side = min(w, h, 260)
            ui.chroot("convert", "/" + os.path.relpath(shot, root), "-crop",
                      f"{side}x{side}+{x + (w - side) // 2}+{y + (h - side) // 2 + 12}",
                      "+repage", "PNG24:/" + WORK + "/view.png")
            shutil.copy(os.path.join(ui.work, "view.png"), os.path.join(
                docs, "viewport_" + ("live.png" if name.startswith("04") else "baked.png")))
    shutil.copy(os.path.join(ui.work, "blender.log"), args.out) if log else None
    result = dict(checks=ui.checks, seconds=round(time.time() - t0, 1), state=state,
                  shots=[os.path.basename(s) for s in ui.shots])
    with open(os.path.join(args.out, "results.json"), "w") as fh:
        json.dump(result, fh, indent=1)
    failed = [c for c in ui.checks if not c["ok"]]
    print(f"ui_window: {len(ui.checks) - len(failed)} / {len(ui.checks)} checks passed "
          f"in {result['seconds']} s", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
