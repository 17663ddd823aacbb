"""test_install.py - README's two ways to get the package work, offline, with Debian's own
setuptools and pip: `pip install ./clients/python` in a venv that sees Debian's packages
(the message classes generated inside the package by setup.py), and PYTHONPATH on the
source and the build tree. (The venv is made --without-pip and runs Debian's pip, which
it sees: the same install, without the 10 to 30 s ensurepip takes to copy pip in.)"""
import os
import shutil
import subprocess
import sys
import tempfile

from conftest import BUILD, SOURCE

CHECK = ("import physarum, sys; print(physarum.__file__); "
         "print(physarum.blobs_t.__module__, sys.modules['physarum.blobs_t'].__file__); "
         "m = physarum.status_t(); m.mode = 'paused'; "
         "print(physarum.decode('status_t', m.encode()).mode); "
         "t = physarum.Telemetry(channels=('STATUS',)); t.close(); print('telemetry ok')")


def run(python, env, cwd):
    return subprocess.run([python, "-c", CHECK], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=60)


def clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "PHYSARUM"))}
    env.update(extra)
    return env


def test_pip_install_offline_into_a_venv():
    with tempfile.TemporaryDirectory() as tmp:
        # a copy of the tree's parts, so that the in-place build writes nothing into it
        shutil.copytree(os.path.join(SOURCE, "clients", "python"),
                        os.path.join(tmp, "src", "clients", "python"),
                        ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
        shutil.copytree(os.path.join(SOURCE, "msgs"), os.path.join(tmp, "src", "msgs"))
        venv = os.path.join(tmp, "venv")
        subprocess.run(["/usr/bin/python3", "-m", "venv", "--system-site-packages",
                        "--without-pip", venv], check=True, timeout=120)
        pip = subprocess.run([os.path.join(venv, "bin", "python"), "-m", "pip", "install",
                              "--no-index", os.path.join(tmp, "src", "clients", "python")],
                             capture_output=True, text=True, env=clean_env(), timeout=300)
        assert pip.returncode == 0, pip.stdout[-2000:] + pip.stderr[-2000:]
        p = run(os.path.join(venv, "bin", "python"), clean_env(), cwd=tmp)
        assert p.returncode == 0, p.stderr
        lines = p.stdout.splitlines()
        site = os.path.join(venv, "lib")
        assert lines[0].startswith(site) and lines[1].split()[1].startswith(site), lines
        assert lines[2:] == ["paused", "telemetry ok"]


def test_pythonpath_on_the_source_and_build_trees():
    path = os.path.join(SOURCE, "clients", "python") + os.pathsep + \
        os.path.join(BUILD, "msgs", "python")
    with tempfile.TemporaryDirectory() as tmp:
        p = run(sys.executable, clean_env(PYTHONPATH=path, PYTHONDONTWRITEBYTECODE="1"), tmp)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[1].split()[1].startswith(os.path.join(BUILD, "msgs", "python"))


def test_without_the_generated_classes_the_client_works_and_telemetry_says_why():
    code = ("import physarum; c = physarum.Client('tcp://127.0.0.1:1'); c.close()\n"
            "try:\n    physarum.Telemetry()\nexcept ImportError as e:\n    print(e)")
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp,
                           env=clean_env(PYTHONPATH=os.path.join(SOURCE, "clients", "python"),
                                         PYTHONDONTWRITEBYTECODE="1"))
    assert p.returncode == 0, p.stderr
    assert "lcm-gen --python" in p.stdout and "build/msgs/python" in p.stdout
