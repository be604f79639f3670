#!/usr/bin/python3
"""Checks that `deploy/install.sh --runtime` installs every shared library the built binaries
load, i.e. that the Dockerfile's runtime stage can run what its build stage built.

For each binary: `ldd` -> library files -> owning Debian package (`dpkg -S`). Each package
must be in the dependency closure (Depends + Pre-Depends, read with dpkg-query) of the
runtime package list parsed from install.sh, or be Essential / Priority required (present in
every debian:12-slim). Also checks that every package install.sh names exists in Debian.

A library that several packages can provide (BLAS / LAPACK: liblapack3, libatlas3-base,
libopenblas0-*) is satisfied by any of them, so this machine's provider need not be the one the
runtime list brings. It passes when either
  - its path resolves through an alternatives link (/etc/alternatives/NAME, managed by
    `update-alternatives`) and one of that group's alternatives exists here and belongs to a
    package of the closure, or
  - its owner Provides the library's soname (e.g. `liblapack.so.3`) and a dependency of the
    closure names that soname (`liblapack3 | liblapack.so.3`): whichever package apt picks
    for it in the runtime image ships the library.

Usage: check_runtime_libs.py INSTALL_SH BINARY...
"""

import functools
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

    FIELDS = ("Package", "Status", "Essential", "Priority", "Depends", "Pre-Depends", "Provides")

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
        """(installed packages reached from roots, every name their dependencies list).

        The names include the alternatives not installed here and virtual packages (sonames
        such as liblapack.so.3), which any of their providers satisfies."""
        seen, depended, todo = set(), set(roots), [p for p in roots if self.installed(p)]
        while todo:
            package = todo.pop()
            if package in seen:
                continue
            seen.add(package)
            for name in self.depended_names(package):
                depended.add(name)
                if self.installed(name):
                    todo.append(name)
        return seen, depended

    def depended_names(self, package):
        """Package names in Depends + Pre-Depends, every alternative of every clause."""
        fields = self.packages[package]
        depends = ",".join(filter(None, [fields.get("Depends"), fields.get("Pre-Depends")]))
        return [n for n in (package_name(a) for a in re.split(r"[,|]", depends)) if n]

    def provides(self, package):
        """The virtual package names `package` Provides."""
        provides = self.packages.get(package, {}).get("Provides", "")
        return {n for n in (package_name(p) for p in provides.split(",")) if n}

    def base_image_package(self, package):
        fields = self.packages.get(package, {})
        return fields.get("Essential") == "yes" or fields.get("Priority") == "required"


def package_name(relation):
    """'liblapack3 (>= 3.9) ' -> 'liblapack3'; 'python3:any' -> 'python3'."""
    return relation.strip().split(" ")[0].split(":")[0]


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


@functools.lru_cache(maxsize=None)
def alternatives_selections():
    """Alternatives group name -> the file it selects (`update-alternatives --get-selections`)."""
    result = subprocess.run(["update-alternatives", "--get-selections"], capture_output=True,
                            text=True)
    return {fields[0]: fields[2] for fields in map(str.split, result.stdout.splitlines())
            if len(fields) == 3}


def alternatives_group(library):
    """The alternatives group whose link `library`'s symlinks pass through, or None. A link is
    a group's when it is named after the group and resolves to the file the group selects."""
    path = os.path.abspath(library)
    for _ in range(40):  # symlink hops; more is a loop
        if not os.path.islink(path):
            return None
        path = os.path.normpath(os.path.join(os.path.dirname(path), os.readlink(path)))
        selected = alternatives_selections().get(os.path.basename(path))
        if selected and os.path.realpath(path) == os.path.realpath(selected):
            return os.path.basename(path)
    return None


def alternatives(group):
    """The files registered as alternatives of `group` (`update-alternatives --query`)."""
    result = subprocess.run(["update-alternatives", "--query", group], capture_output=True,
                            text=True)
    return [line.partition(":")[2].strip() for line in result.stdout.splitlines()
            if line.startswith("Alternative:")]


def runtime_provider(dpkg, library, package, closure, depended):
    """How the runtime packages provide `library` although its owner here, `package`, is not
    among them (a sentence), or None when they do not. closure, depended: Dpkg.closure's."""
    group = alternatives_group(library)
    if group:
        candidates = [path for path in alternatives(group) if os.path.exists(path)]
        for path, owner in sorted(owners(candidates).items()):
            if owner in closure:
                return "alternative %s of %s belongs to %s" % (path, group, owner)
    soname = os.path.basename(library)
    if soname in depended and soname in dpkg.provides(package):
        return "%s Provides %s, which the runtime packages depend on" % (package, soname)
    return None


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
    provided, depended = dpkg.closure(runtime)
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
            if package in provided or dpkg.base_image_package(package):
                continue
            how = runtime_provider(dpkg, library, package, provided, depended)
            if how:
                print("%s: %s is %s's here; %s" % (binary, library, package, how))
            else:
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
