#!/usr/bin/python3
"""Checks that `deploy/install.sh --runtime` installs every shared library the built binaries
load, i.e. that the Dockerfile's runtime stage can run what its build stage built.

For each binary: `ldd` -> library files -> owning Debian package (`dpkg -S`). Each package
must be in the dependency closure (Depends + Pre-Depends, read with dpkg-query) of the
runtime package list parsed from install.sh, or be Essential / Priority required (present in
every debian:12-slim). Also checks that every package install.sh names exists in Debian.

Usage: check_runtime_libs.py INSTALL_SH BINARY...
"""

import os
import re
import subprocess
import sys


def packages_from_install_sh(path, array):
    text = open(path, encoding="utf-8").read()
    m = re.search(r"^%s=\((.*?)^\)" % array, text, re.S | re.M)
    if not m:
        sys.exit("no %s=( ... ) in %s" % (array, path))
    body = "\n".join(line.split("#")[0] for line in m.group(1).splitlines())
    return body.split()


class Dpkg:
    """Every installed package's fields, read with one dpkg-query call."""

    FIELDS = ("Package", "Status", "Essential", "Priority", "Depends", "Pre-Depends")

    def __init__(self):
        fmt = "\t".join("${%s}" % f for f in self.FIELDS) + "\n"
        out = subprocess.run(["dpkg-query", "-W", "-f=" + fmt], capture_output=True, text=True,
                             check=True).stdout
        self.packages = {}
        for line in out.splitlines():
            values = dict(zip(self.FIELDS, line.split("\t")))
            if "install ok installed" in values.get("Status", ""):
                self.packages[values["Package"]] = values

    def installed(self, package):
        return package in self.packages

    def known_to_debian(self, package):
        if self.installed(package):
            return True
        return subprocess.run(["apt-cache", "show", package], capture_output=True).returncode == 0

    def closure(self, roots):
        seen, todo = set(), [p for p in roots if self.installed(p)]
        while todo:
            package = todo.pop()
            if package in seen:
                continue
            seen.add(package)
            fields = self.packages[package]
            depends = ",".join(filter(None, [fields.get("Depends"), fields.get("Pre-Depends")]))
            for clause in depends.split(","):
                for alternative in clause.split("|"):
                    name = alternative.strip().split(" ")[0].split(":")[0]
                    if name and self.installed(name):
                        todo.append(name)
        return seen

    def base_image_package(self, package):
        fields = self.packages.get(package, {})
        return fields.get("Essential") == "yes" or fields.get("Priority") == "required"


def owners(libraries):
    """library path -> owning package, with one `dpkg -S` call (merged /usr: both spellings)."""
    candidates = {}
    for library in libraries:
        for path in {library, os.path.realpath(library)}:
            for spelling in (path, path[4:] if path.startswith("/usr/") else "/usr" + path):
                candidates[spelling] = library
    result = subprocess.run(["dpkg", "-S"] + sorted(candidates), capture_output=True, text=True)
    found = {}
    for line in result.stdout.splitlines():
        package, _, path = line.partition(": ")
        if path in candidates and ", " not in package:
            found.setdefault(candidates[path], package.split(":")[0])
    return found


def linked_libraries(binary):
    out = subprocess.run(["ldd", binary], capture_output=True, text=True, check=True).stdout
    libraries = []
    for line in out.splitlines():
        if "not found" in line:
            sys.exit("%s: %s" % (binary, line.strip()))
        m = re.search(r"=>\s+(/\S+)", line) or re.match(r"\s*(/\S+)", line)
        if m:
            libraries.append(m.group(1))
    return libraries


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    install_sh, binaries = sys.argv[1], sys.argv[2:]
    dpkg = Dpkg()
    failures = []
    runtime = packages_from_install_sh(install_sh, "runtime_packages")
    build = packages_from_install_sh(install_sh, "build_packages")
    for package in runtime + build:
        if not dpkg.known_to_debian(package):
            failures.append("install.sh names '%s', which Debian does not have" % package)
    for package in runtime:
        if package.endswith("-dev"):
            failures.append("runtime list holds a -dev package: " + package)
    provided = dpkg.closure(runtime)
    for binary in binaries:
        if not os.path.isfile(binary):
            failures.append("%s does not exist: build it first (deploy/build.sh builds all)" % binary)
            continue
        libraries = linked_libraries(binary)
        owner = owners(libraries)
        checked = 0
        for library in libraries:
            package = owner.get(library)
            if package is None:
                if os.path.realpath(library).startswith(os.path.realpath(os.path.dirname(binary))):
                    failures.append("%s links a library from the build tree: %s" % (binary, library))
                continue  # e.g. a library outside any package
            checked += 1
            if package not in provided and not dpkg.base_image_package(package):
                failures.append("%s needs %s (%s), not installed by install.sh --runtime"
                                % (os.path.basename(binary), package, library))
        print("%s: %d of %d libraries checked against their packages"
              % (binary, checked, len(libraries)))
        if checked == 0:
            failures.append("%s: no library resolved to a package (dpkg -S failing?)" % binary)
    for failure in failures:
        print("FAIL:", failure)
    if failures:
        sys.exit(1)
    print("runtime package list covers every linked library (%d packages in closure)" % len(provided))


if __name__ == "__main__":
    main()
