#!/usr/bin/python3
"""Tests check_runtime_libs.py on a made-up machine: ldd, dpkg, dpkg-query, apt-cache and
update-alternatives are stand-ins on PATH that answer from a fixture, and the libraries are
files and symlinks in a temporary folder, so no package of the real machine matters.

The machine is the one on which the check once failed: libopencv-core406 (the runtime list)
depends on `liblapack3 | liblapack.so.3`, and another package has made libatlas3-base the
provider of liblapack.so.3 through Debian alternatives. The binary's liblapack.so.3 then
resolves to libatlas3-base's file, a package the runtime list does not bring; yet in the
runtime image, whichever provider apt installs ships the library.

Usage: runtime_libs_test.py CHECK_RUNTIME_LIBS_PY
"""

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import unittest

CHECKER = None  # set from argv in main

# One script for every stand-in tool; it answers after its own name (argv[0]).
FAKE_TOOL = textwrap.dedent(r'''
    #!/usr/bin/python3
    import json, os, re, sys
    fixture = json.load(open(os.environ["FAKE_FIXTURE"]))
    tool, args = os.path.basename(sys.argv[0]), sys.argv[1:]
    if tool == "dpkg-query":  # -W -f=FORMAT: every installed package
        fmt = args[1][len("-f="):]
        for name, fields in fixture["packages"].items():
            fields = dict({"Package": name, "Status": "install ok installed"}, **fields)
            sys.stdout.write(re.sub(r"\$\{([^}]+)\}", lambda m: fields.get(m.group(1), ""), fmt))
    elif tool == "dpkg":  # -S PATH...
        missing = [p for p in args[1:] if p not in fixture["files"]]
        for path in args[1:]:
            if path in fixture["files"]:
                print("%s:amd64: %s" % (fixture["files"][path], path))
        for path in missing:
            print("dpkg-query: no path found matching pattern " + path, file=sys.stderr)
        sys.exit(1 if missing else 0)
    elif tool == "apt-cache":  # show PACKAGE
        sys.exit(0 if args[-1] in fixture["packages"] else 100)
    elif tool == "ldd":  # BINARY
        for soname, path in fixture["ldd"]:
            print("\t%s => %s (0x00007f0000000000)" % (soname, path))
    elif tool == "update-alternatives":  # --get-selections | --query NAME
        groups = fixture["alternatives"]
        if args == ["--get-selections"]:
            for name, group in groups.items():
                print("%-40s auto     %s" % (name, group["selected"]))
        elif args[0] == "--query" and args[1] in groups:
            group = groups[args[1]]
            print("Name: %s\nLink: %s\nStatus: auto\nBest: %s\nValue: %s"
                  % (args[1], group["link"], group["selected"], group["selected"]))
            for path in group["alternatives"]:
                print("\nAlternative: %s\nPriority: 10" % path)
        else:
            sys.exit(2)
''').lstrip()

GROUP = "liblapack.so.3-x86_64-linux-gnu"


class RuntimeLibsTest(unittest.TestCase):
    def setUp(self):
        self.work = tempfile.TemporaryDirectory()
        self.root = self.work.name
        self.bin = self.path("fakebin")
        os.makedirs(self.bin)
        with open(os.path.join(self.bin, "fake_tool"), "w") as f:
            f.write(FAKE_TOOL)
        os.chmod(os.path.join(self.bin, "fake_tool"), 0o755)
        for tool in ("dpkg-query", "dpkg", "apt-cache", "ldd", "update-alternatives"):
            os.symlink("fake_tool", os.path.join(self.bin, tool))
        self.install_sh = self.write("deploy/install.sh",
                                     "runtime_packages=(\n  libopencv-core406\n)\n"
                                     "build_packages=(\n  cmake\n)\n")
        self.binary = self.write("build/haustra-server", "")
        # Libraries: OpenCV and libc plainly; liblapack.so.3 through the alternatives link,
        # which selects libatlas3-base's copy over liblapack3's.
        self.opencv = self.write("usr/lib/libopencv_core.so.406", "")
        self.libc = self.write("usr/lib/libc.so.6", "")
        self.atlas = self.write("usr/lib/atlas/liblapack.so.3", "")
        self.lapack = self.write("usr/lib/lapack/liblapack.so.3", "")
        link, alternative = self.path("usr/lib/liblapack.so.3"), self.path("etc/alternatives", GROUP)
        os.makedirs(os.path.dirname(alternative))
        os.symlink(self.atlas, alternative)
        os.symlink(alternative, link)
        self.fixture = {
            "packages": {
                "libopencv-core406": {"Depends": "libblas3 | libblas.so.3, libc6 (>= 2.34), "
                                                 "liblapack3 | liblapack.so.3"},
                "libc6": {"Priority": "required"},
                "liblapack3": {"Provides": "liblapack.so.3"},
                "libatlas3-base": {"Provides": "libblas.so.3, liblapack.so.3",
                                   "Depends": "libc6 (>= 2.29)"},
                "cmake": {"Depends": "libc6"},
            },
            "files": {self.opencv: "libopencv-core406", self.libc: "libc6",
                      self.atlas: "libatlas3-base", self.lapack: "liblapack3"},
            "ldd": [["libopencv_core.so.406", self.opencv], ["liblapack.so.3", link],
                    ["libc.so.6", self.libc]],
            "alternatives": {GROUP: {"link": link, "selected": self.atlas,
                                     "alternatives": [self.atlas, self.lapack]}},
        }

    def tearDown(self):
        self.work.cleanup()

    def path(self, *parts):
        return os.path.join(self.root, *parts)

    def write(self, relative, text):
        path = self.path(relative)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            f.write(text)
        return path

    def check(self):
        """Runs the checker on the fixture: (exit code, stdout + stderr)."""
        fixture = self.path("fixture.json")
        with open(fixture, "w") as f:
            json.dump(self.fixture, f)
        env = dict(os.environ, PATH=self.bin + os.pathsep + os.environ["PATH"],
                   FAKE_FIXTURE=fixture)
        result = subprocess.run([sys.executable, CHECKER, self.install_sh, self.binary],
                                capture_output=True, text=True, env=env)
        return result.returncode, result.stdout + result.stderr

    def assert_passes(self):
        code, output = self.check()
        self.assertEqual(code, 0, output)
        self.assertIn("3 of 3 libraries checked", output)
        return output

    def assert_fails_needing(self, package, library):
        code, output = self.check()
        self.assertEqual(code, 1, output)
        self.assertIn("FAIL: haustra-server needs %s (%s), not installed by install.sh --runtime"
                      % (package, library), output)

    def remove_package(self, name):
        del self.fixture["packages"][name]
        self.fixture["files"] = {p: n for p, n in self.fixture["files"].items() if n != name}

    # The machine of the failure: both providers installed, atlas selected.
    def test_provider_selected_by_alternatives_is_accepted(self):
        output = self.assert_passes()
        self.assertIn("is libatlas3-base's here", output)

    # Alternatives alone: atlas declares no Provides; liblapack3, a registered alternative
    # whose file exists, is in the closure.
    def test_registered_alternative_in_the_closure_suffices(self):
        del self.fixture["packages"]["libatlas3-base"]["Provides"]
        output = self.assert_passes()
        self.assertIn("belongs to liblapack3", output)

    # The soname alone: liblapack3 is not installed here (atlas satisfied the dependency), and
    # atlas is the group's only alternative; the closure depends on liblapack.so.3, which
    # atlas Provides.
    def test_provided_soname_the_closure_depends_on_suffices(self):
        self.remove_package("liblapack3")
        os.remove(self.lapack)
        self.fixture["alternatives"][GROUP]["alternatives"] = [self.atlas]
        output = self.assert_passes()
        self.assertIn("libatlas3-base Provides liblapack.so.3", output)

    # A registered alternative whose file is gone provides nothing.
    def test_alternative_whose_file_is_missing_does_not_count(self):
        del self.fixture["packages"]["libatlas3-base"]["Provides"]
        os.remove(self.lapack)
        self.assert_fails_needing("libatlas3-base", self.path("usr/lib/liblapack.so.3"))

    # When nothing in the runtime list needs LAPACK, neither rule may accept atlas's copy.
    def test_provider_of_a_library_the_runtime_list_does_not_need_fails(self):
        self.fixture["packages"]["libopencv-core406"]["Depends"] = "libc6 (>= 2.34)"
        self.assert_fails_needing("libatlas3-base", self.path("usr/lib/liblapack.so.3"))

    # An ordinary library of a package outside the closure still fails.
    def test_package_outside_the_runtime_closure_fails(self):
        extra = self.write("usr/lib/libextra.so.1", "")
        self.fixture["packages"]["libextra1"] = {}
        self.fixture["files"][extra] = "libextra1"
        self.fixture["ldd"].append(["libextra.so.1", extra])
        code, output = self.check()
        self.assertEqual(code, 1, output)
        self.assertIn("FAIL: haustra-server needs libextra1 (%s)" % extra, output)
        self.assertNotIn("needs libatlas3-base", output)


def main():
    global CHECKER
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    CHECKER = sys.argv.pop(1)
    unittest.main(verbosity=2)


if __name__ == "__main__":
    main()
