"""setup.py - installs the physarum package with Debian's setuptools, offline:

    pip install --no-build-isolation --no-index ./clients/python

Building runs `lcm-gen --python` (Debian's liblcm-bin) on msgs/*.lcm of this tree and
puts the generated message classes inside the package, so the installed copy needs
nothing from the build tree. PHYSARUM_MSGS names another directory of .lcm files.
README "The Python package" has the details, and the PYTHONPATH way without installing.
"""
import glob
import os
import shutil
import subprocess
import tempfile

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))
MSGS = os.environ.get("PHYSARUM_MSGS", os.path.join(HERE, "..", "..", "msgs"))


class build_with_lcm_types(build_py):
    """build_py, then the lcm-gen classes into the built package (not the source tree)."""

    def run(self):
        super().run()
        lcm_files = sorted(glob.glob(os.path.join(MSGS, "*.lcm")))
        if not lcm_files:
            raise SystemExit(f"setup.py: no .lcm files in {MSGS}: build from the physarumd "
                             "tree, or set PHYSARUM_MSGS")
        lcm_gen = shutil.which("lcm-gen")
        if not lcm_gen:
            raise SystemExit("setup.py: lcm-gen not found: apt-get install liblcm-bin")
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([lcm_gen, "--python", "--ppath", tmp] + lcm_files, check=True)
            target = os.path.join(self.build_lib, "physarum")
            for path in glob.glob(os.path.join(tmp, "physarum", "*.py")):
                if os.path.basename(path) != "__init__.py":  # ours binds the classes
                    shutil.copy(path, target)


setup(
    name="physarum",
    version="0.2.0",
    description="Client of physarumd: commands over ZeroMQ, LCM telemetry, numpy frames",
    packages=["physarum"],
    python_requires=">=3.9",
    # Debian's python3-zmq and python3-msgpack (numpy only for Frame.array): declared
    # for the record; pip finds them installed and fetches nothing.
    install_requires=["pyzmq", "msgpack"],
    extras_require={"numpy": ["numpy"]},
    cmdclass={"build_py": build_with_lcm_types},
)
