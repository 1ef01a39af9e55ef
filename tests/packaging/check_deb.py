#!/usr/bin/env python3
"""Checks of the .deb packages that `make package` builds (packaging/README.md).

  check_deb.py contents DEB --kind rt|host --version V --arch A [--source DIR] [--with-sim]
      dpkg-deb --info / --contents: the fields, the exact file list with modes and owners, the conffiles, the
      maintainer scripts; the binaries' architecture; every library they need named in Depends (computed).
  check_deb.py lintian DEB                      lintian, no errors (warnings and infos are printed)
  check_deb.py qemu DEB --version V             the arm64 lancio-rt under qemu-aarch64: --version, --check-config
  check_deb.py install RT_DEB [HOST_DEB] --version V
      root: apt install, the installed files at work (--version, --check-config as user lancio, systemd-analyze
      verify of the unit), remove, purge; the machine as it was before.
  check_deb.py upgrade RT_DEB --version V --source DIR --build DIR [--cmake-arg ARG ...]
      root: builds version V+1 (LANCIO_VERSION_OVERRIDE, a build dir of its own), installs V, edits
      /etc/lancio/lancio-rt.toml, upgrades to V+1: the edit survives.

Exit status 0 passed, 1 failed, 77 skipped (the reason is printed: not root, lancio-rt already on this machine).
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SKIP = 77
CONFIG = "/etc/lancio/lancio-rt.toml"
UNIT = "/usr/lib/systemd/system/lancio-rt.service"
SYSUSERS_DEPENDS = "systemd | systemd-standalone-sysusers | systemd-sysusers"
# ELF e_machine per Debian architecture.
ELF_MACHINE = {"amd64": 62, "arm64": 183}


class Failure(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Failure(what)
    print(f"ok: {what}")


def run(cmd, check_rc=True, **kw):
    p = subprocess.run(cmd, text=True, capture_output=True, **kw)
    if check_rc and p.returncode != 0:
        raise Failure(f"{' '.join(map(str, cmd))} exited {p.returncode}:\n{p.stdout}{p.stderr}")
    return p


def skip(why):
    print(f"SKIPPED: check_deb.py {sys.argv[1]}: {why}")
    sys.exit(SKIP)


# ---- dpkg-deb --info / --contents -----------------------------------------------------------------------------


def deb_fields(deb):
    """The control fields (dpkg-deb --field), continuation lines joined."""
    out = run(["dpkg-deb", "--field", str(deb)]).stdout
    fields, key = {}, None
    for line in out.splitlines():
        if line.startswith((" ", "\t")) and key:
            fields[key] += "\n" + line.strip()
        elif ":" in line:
            key, _, value = line.partition(":")
            fields[key] = value.strip()
    return fields


def deb_contents(deb):
    """dpkg-deb --contents as {path: (mode string, owner, link target or None)}."""
    entries = {}
    for line in run(["dpkg-deb", "--contents", str(deb)]).stdout.splitlines():
        parts = line.split(None, 5)  # mode owner size date time path[ -> target]
        if len(parts) < 6:
            raise Failure(f"dpkg-deb --contents: cannot read line '{line}'")
        mode, owner, name = parts[0], parts[1], parts[5]
        target = None
        if mode.startswith("l") and " -> " in name:
            name, target = name.split(" -> ", 1)
        path = "/" + name.removeprefix("./").rstrip("/")
        entries[path if path != "/" else "/"] = (mode, owner, target)
    return entries


def control_members(deb):
    """dpkg-deb --info's list of control members: {name: executable?}."""
    members = {}
    for line in run(["dpkg-deb", "--info", str(deb)]).stdout.splitlines():
        m = re.match(r"^\s+\d+ bytes,\s+\d+ lines\s+(\*?)\s+(\S+)", line)
        if m:
            members[m.group(2)] = m.group(1) == "*"
    return members


def depends_names(depends):
    """Package names in a Depends field, each alternative's first word."""
    names = set()
    for clause in depends.split(","):
        for alt in clause.split("|"):
            alt = alt.strip()
            if alt:
                names.add(alt.split()[0].split(":")[0])
    return names


def elf_machine(path):
    with open(path, "rb") as f:
        head = f.read(20)
    if head[:4] != b"\x7fELF":
        return None
    return int.from_bytes(head[18:20], "little" if head[5] == 1 else "big")


def needed_libraries(path):
    out = run(["readelf", "-d", str(path)]).stdout
    return re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", out)


def owner_package(soname, multiarch):
    """The Debian package that holds the library `soname` in this architecture's multiarch directories (dpkg -S)."""
    for d in (f"/lib/{multiarch}", f"/usr/lib/{multiarch}"):
        path = os.path.join(d, soname)
        if os.path.exists(path):
            p = run(["dpkg", "-S", path], check_rc=False)
            if p.returncode == 0:
                return p.stdout.split(":")[0].strip()
    return None


def expected_files(kind, source, with_sim):
    """{path: mode string} of every file (not directory) the package must hold, and nothing else."""
    if kind == "rt":
        files = {
            CONFIG: "-rw-r--r--",
            "/usr/bin/lancio-rt": "-rwxr-xr-x",
            "/usr/bin/lancio-rt-telemetry": "-rwxr-xr-x",
            UNIT: "-rw-r--r--",
            "/usr/lib/sysusers.d/lancio.conf": "-rw-r--r--",
        }
        doc = "/usr/share/doc/lancio-rt"
        files.update({f"{doc}/{n}": "-rw-r--r--" for n in ("copyright", "changelog.gz", "README.md")})
        return files
    files = {"/usr/bin/lancio": "-rwxr-xr-x"}
    if with_sim:
        files["/usr/bin/lancio-sim"] = "-rwxr-xr-x"
    doc = "/usr/share/doc/lancio"
    for n in ("copyright", "changelog.gz", "README.md", "lancio-sim/README.md", "examples/lancio-rt.example.toml"):
        files[f"{doc}/{n}"] = "-rw-r--r--"
    for md in sorted((Path(source) / "docs").rglob("*.md")):
        files[f"{doc}/docs/{md.relative_to(Path(source) / 'docs')}"] = "-rw-r--r--"
    return files


def cmd_contents(a):
    deb = Path(a.deb)
    name = {"rt": "lancio-rt", "host": "lancio"}[a.kind]
    fields = deb_fields(deb)
    check(fields.get("Package") == name, f"Package: {name} (is {fields.get('Package')})")
    check(fields.get("Version") == a.version, f"Version: {a.version} (is {fields.get('Version')})")
    check(fields.get("Architecture") == a.arch, f"Architecture: {a.arch} (is {fields.get('Architecture')})")
    for key in ("Maintainer", "Section", "Priority", "Description", "Installed-Size"):
        check(fields.get(key, "") != "", f"field {key} set")
    check("\n" in fields["Description"], "Description has an extended description")
    depends = fields.get("Depends", "")

    entries = deb_contents(deb)
    want = expected_files(a.kind, a.source, a.with_sim)
    files = {p: e for p, e in entries.items() if not e[0].startswith("d")}
    check(sorted(files) == sorted(want),
          f"exactly the expected files ({len(want)})"
          + ("" if sorted(files) == sorted(want) else
             f": missing {sorted(set(want) - set(files))}, unexpected {sorted(set(files) - set(want))}"))
    for path, mode in sorted(want.items()):
        check(files[path][0] == mode, f"{path} mode {mode} (is {files[path][0]})")
    bad_owner = [p for p, e in entries.items() if e[1] != "root/root"]
    check(not bad_owner, f"every entry owned by root/root {bad_owner if bad_owner else ''}")
    bad_dirs = [p for p, e in entries.items() if e[0].startswith("d") and e[0] != "drwxr-xr-x"]
    check(not bad_dirs, f"every directory drwxr-xr-x {bad_dirs if bad_dirs else ''}")

    members = control_members(deb)
    with tempfile.TemporaryDirectory() as tmp:
        run(["dpkg-deb", "--extract", str(deb), tmp])
        run(["dpkg-deb", "--control", str(deb), f"{tmp}/DEBIAN"])
        root = Path(tmp)
        if a.kind == "rt":
            for script in ("postinst", "prerm", "postrm"):
                check(members.get(script) is True, f"maintainer script {script} present and executable")
                run(["sh", "-n", str(root / "DEBIAN" / script)])
            conffiles_file = root / "DEBIAN" / "conffiles"
            conffiles = conffiles_file.read_text().split() if conffiles_file.exists() else []
            check(conffiles == [CONFIG], f"conffiles is exactly {CONFIG} (is {conffiles})")
            check(SYSUSERS_DEPENDS in depends, f"Depends names the sysusers provider postinst runs")
            unit = (root / UNIT.lstrip("/")).read_text()
            exec_start = re.search(r"^ExecStart=(\S+) --config (\S+)$", unit, re.M)
            check(exec_start is not None, "the unit has ExecStart=BINARY --config FILE")
            check(exec_start.group(1) == "/usr/bin/lancio-rt", f"the unit runs the packaged /usr/bin/lancio-rt "
                  f"(is {exec_start.group(1)})")
            check(exec_start.group(2) == CONFIG, f"the unit reads the conffile (is {exec_start.group(2)})")
            check(re.search(r'^can = "can0"(\s|$)', (root / CONFIG.lstrip("/")).read_text(), re.M) is not None,
                  "the packaged config's bus is can0")
            check(re.search(r"^u lancio ", (root / "usr/lib/sysusers.d/lancio.conf").read_text(), re.M)
                  is not None, "the sysusers file makes the user lancio")
        else:
            check(not (root / "DEBIAN" / "conffiles").exists(), "no conffiles")

        # Binaries: the package's architecture; each library they need comes from a package named in Depends.
        multiarch = run(["dpkg-architecture", "-A", a.arch, "-qDEB_HOST_MULTIARCH"]).stdout.strip()
        elves = [p for p in sorted(root.rglob("*")) if p.is_file() and not p.is_relative_to(root / "DEBIAN")
                 and elf_machine(p) is not None]
        check(len(elves) == sum(1 for p in want if p.startswith("/usr/bin/")), f"{len(elves)} ELF binaries")
        names = depends_names(depends)
        for elf in elves:
            rel = "/" + str(elf.relative_to(root))
            check(elf_machine(elf) == ELF_MACHINE[a.arch], f"{rel} is an {a.arch} binary")
            check(".symtab" not in run(["readelf", "-S", "-W", str(elf)]).stdout, f"{rel} is stripped")
            for soname in needed_libraries(elf):
                pkg = owner_package(soname, multiarch)
                check(pkg is not None, f"{rel} needs {soname}, which an {a.arch} package on this machine holds")
                check(pkg in names, f"{rel} needs {soname} of {pkg}: Depends names {pkg}"
                      + ("" if pkg in names else f" (Depends: {depends})"))
                check(re.search(rf"(^|[,|]\s*){re.escape(pkg)} \(>= [^)]+\)", depends) is not None,
                      f"Depends on {pkg} has a minimum version (from its symbols/shlibs file)")
        print(f"Depends: {depends}")
    return 0


# ---- lintian --------------------------------------------------------------------------------------------------


def cmd_lintian(a):
    cmd = ["lintian", "--display-level", ">=info"]
    if os.geteuid() == 0:
        cmd.append("--allow-root")
    p = run(cmd + [a.deb], check_rc=False)
    out = p.stdout + p.stderr
    print(out, end="")
    tags = [l for l in out.splitlines() if re.match(r"^[EWIPX]: ", l)]
    errors = [l for l in tags if l.startswith("E: ")]
    print(f"lintian: {len(errors)} errors, {sum(l.startswith('W: ') for l in tags)} warnings, "
          f"{sum(l.startswith('I: ') for l in tags)} infos")
    check(not errors, f"lintian {Path(a.deb).name}: no errors")
    check(p.returncode == 0, f"lintian exit status 0 (is {p.returncode})")
    return 0


# ---- the arm64 binary under qemu ------------------------------------------------------------------------------


def cmd_qemu(a):
    qemu = shutil.which("qemu-aarch64")
    check(qemu is not None, "qemu-aarch64 found (Debian package qemu-user: make deps-cross)")
    check(os.path.exists("/lib/ld-linux-aarch64.so.1"),
          "the arm64 C runtime is installed (libc6:arm64: make deps-package)")
    with tempfile.TemporaryDirectory() as tmp:
        run(["dpkg-deb", "--extract", a.deb, tmp])
        rt = f"{tmp}/usr/bin/lancio-rt"
        check(elf_machine(rt) == ELF_MACHINE["arm64"], "the packaged lancio-rt is an arm64 binary")
        # No -L: the binary finds its interpreter and libraries where the arm64 packages named in Depends put them.
        p = run([qemu, rt, "--version"])
        check(p.stdout.strip() == f"lancio-rt {a.version}", f"lancio-rt --version under qemu: '{p.stdout.strip()}'")
        config = f"{tmp}{CONFIG}"
        p = run([qemu, rt, "--config", config, "--check-config"])
        check("is valid" in p.stdout, f"--check-config of the packaged config under qemu: {p.stdout.strip()}")
        broken = f"{tmp}/broken.toml"
        Path(broken).write_text(Path(config).read_text().replace('can = "can0"', 'can = "a-name-longer-than-15"'))
        p = run([qemu, rt, "--config", broken, "--check-config"], check_rc=False)
        check(p.returncode != 0, f"--check-config under qemu refuses a bad config: {p.stderr.strip()}")
        p = run([qemu, f"{tmp}/usr/bin/lancio-rt-telemetry", "--help"])
        check(p.returncode == 0, "lancio-rt-telemetry --help under qemu")
    return 0


# ---- install / remove / upgrade on this machine (root) --------------------------------------------------------


def dpkg_status(pkg):
    p = run(["dpkg-query", "-W", "-f=${db:Status-Abbrev} ${Version}", pkg], check_rc=False)
    return p.stdout.strip() if p.returncode == 0 else ""


def guard_machine(packages):
    """Skip unless root on a machine where the test cannot clobber anything of someone else's."""
    if os.geteuid() != 0:
        skip("installs and removes packages on this machine: runs only as root (CI runs as root)")
    for pkg in packages:
        status = dpkg_status(pkg)
        if status and not status.startswith("un"):
            skip(f"{pkg} is already on this machine ({status}): the test would remove it, so it leaves it alone")
    for path in (CONFIG, "/usr/bin/lancio-rt", "/usr/bin/lancio", "/usr/bin/lancio-sim", UNIT):
        if os.path.exists(path):
            skip(f"{path} exists (installed by hand?): the test would replace it, so it leaves the machine alone")


class Machine:
    """Installs packages with apt and, whatever happens, purges them and removes the user lancio it created."""

    def __init__(self, packages):
        self.packages = packages
        self.user_existed = run(["getent", "passwd", "lancio"], check_rc=False).returncode == 0
        self.env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")

    def apt(self, *args):
        print(f"$ apt-get {' '.join(args)}")
        p = run(["apt-get", "-y", "-q", "--no-install-recommends", *args], env=self.env, check_rc=False)
        print(p.stdout[-3000:], p.stderr[-3000:], sep="")
        if p.returncode != 0:
            raise Failure(f"apt-get {' '.join(args)} exited {p.returncode}")
        return p

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        installed = [p for p in self.packages if dpkg_status(p)[:2] not in ("", "un")]
        if installed:
            run(["apt-get", "-y", "-q", "purge", *installed], env=self.env, check_rc=False)
        if not self.user_existed and run(["getent", "passwd", "lancio"], check_rc=False).returncode == 0:
            run(["userdel", "lancio"], check_rc=False)
        left = [p for p in self.packages if dpkg_status(p)[:2] not in ("", "un")]
        print(f"cleanup: purged {installed or 'nothing'}; user lancio "
              f"{'kept (it was there before)' if self.user_existed else 'removed'}"
              + (f"; STILL INSTALLED: {left}" if left else ""))
        return False


def check_installed_rt(version):
    p = run(["lancio-rt", "--version"])
    check(p.stdout.strip() == f"lancio-rt {version}", f"lancio-rt --version: '{p.stdout.strip()}'")
    check(shutil.which("lancio-rt") == "/usr/bin/lancio-rt", "lancio-rt on PATH is /usr/bin/lancio-rt")
    pw = run(["getent", "passwd", "lancio"], check_rc=False)
    check(pw.returncode == 0, "postinst created the user lancio")
    home, shell = pw.stdout.strip().split(":")[5:7]
    check(home == "/var/lib/lancio" and shell.endswith("nologin"), f"user lancio: home {home}, shell {shell}")
    check(run(["getent", "group", "lancio"], check_rc=False).returncode == 0, "postinst created the group lancio")
    p = run(["runuser", "-u", "lancio", "--", "lancio-rt", "--config", CONFIG, "--check-config"])
    check("is valid" in p.stdout, f"as user lancio, --check-config {CONFIG}: {p.stdout.strip()}")
    # verify exits non-zero on a missing or non-executable ExecStart binary; it only prints unknown keys and bad
    # values, so any output is a failure too.
    p = run(["systemd-analyze", "verify", "--man=no", UNIT], check_rc=False)
    check(p.returncode == 0 and (p.stdout + p.stderr).strip() == "",
          f"systemd-analyze verify {UNIT}: exit {p.returncode}, no diagnostics '{(p.stdout + p.stderr).strip()}'")
    p = run(["dpkg-query", "-W", "-f=${Conffiles}", "lancio-rt"])
    check(CONFIG in p.stdout, f"dpkg knows {CONFIG} as a conffile: {p.stdout.strip()}")
    wants = list(Path("/etc/systemd/system").glob("*.wants/lancio-rt.service"))
    check(not wants, f"the service is not enabled {wants if wants else ''}")
    check(run(["lancio-rt-telemetry", "--help"]).returncode == 0, "lancio-rt-telemetry --help")


def cmd_install(a):
    packages = ["lancio-rt"] + (["lancio"] if a.host_deb else [])
    guard_machine(packages)
    debs = [str(Path(a.deb).resolve())] + ([str(Path(a.host_deb).resolve())] if a.host_deb else [])
    with Machine(packages) as m:
        m.apt("install", *debs)
        check_installed_rt(a.version)
        if a.host_deb:
            check(run(["lancio", "--help"]).returncode == 0, "lancio --help")
            if shutil.which("lancio-sim"):
                check(run(["lancio-sim", "--help"]).returncode == 0, "lancio-sim --help")
            m.apt("purge", "lancio")
            check(not os.path.exists("/usr/bin/lancio"), "lancio purged: /usr/bin/lancio gone")
        m.apt("remove", "lancio-rt")
        check(not os.path.exists("/usr/bin/lancio-rt") and not os.path.exists(UNIT),
              "remove: the binaries and the unit are gone")
        check(os.path.exists(CONFIG), f"remove: {CONFIG} stays (a conffile)")
        m.apt("purge", "lancio-rt")
        check(not os.path.exists(CONFIG) and not os.path.exists("/etc/lancio"), f"purge: /etc/lancio is gone")
        check(dpkg_status("lancio-rt")[:2] in ("", "un"), "dpkg no longer knows lancio-rt")
    return 0


def next_version(version):
    m = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)", version)
    return f"{m.group(1)}.{m.group(2)}.{int(m.group(3)) + 1}" if m else f"{version}+1"


def cmd_upgrade(a):
    guard_machine(["lancio-rt"])
    nxt = next_version(a.version)
    check(run(["dpkg", "--compare-versions", nxt, "gt", a.version], check_rc=False).returncode == 0,
          f"{nxt} is a later Debian version than {a.version}")
    build = Path(a.build)
    start = time.monotonic()
    run(["cmake", "-S", a.source, "-B", str(build), f"-DLANCIO_VERSION_OVERRIDE={nxt}", "-DLANCIO_BUILD_TESTS=OFF",
         "-DLANCIO_BUILD_HIL=OFF", "-DLANCIO_BUILD_HOST=OFF", "-DLANCIO_BUILD_BENCHMARKS=OFF", *a.cmake_arg])
    run(["cmake", "--build", str(build), "-j", str(os.cpu_count() or 2)])
    shutil.rmtree(build / "packages", ignore_errors=True)
    run(["cpack", "--config", str(build / "CPackConfig.cmake"), "-B", str(build / "packages")])
    arch = deb_fields(a.deb)["Architecture"]
    deb_next = build / "packages" / f"lancio-rt_{nxt}_{arch}.deb"
    check(deb_next.is_file(), f"built {deb_next.name} in {time.monotonic() - start:.0f} s")

    with Machine(["lancio-rt"]) as m:
        m.apt("install", str(Path(a.deb).resolve()))
        check_installed_rt(a.version)
        text = Path(CONFIG).read_text()
        check('can = "can0"' in text, "the installed config's bus is can0")
        edited = text.replace('can = "can0"', 'can = "can1"') + "# edited on this robot\n"
        Path(CONFIG).write_text(edited)
        m.apt("install", str(deb_next))
        p = run(["dpkg-query", "-W", "-f=${Version}", "lancio-rt"])
        check(p.stdout == nxt, f"lancio-rt {nxt} installed (dpkg: {p.stdout})")
        check(run(["lancio-rt", "--version"]).stdout.strip() == f"lancio-rt {nxt}", "lancio-rt --version is the new one")
        check(Path(CONFIG).read_text() == edited, f"{CONFIG} after the upgrade: the edit survived byte for byte")
        left = sorted(str(p) for p in Path("/etc/lancio").glob("lancio-rt.toml.dpkg-*"))
        check(not left, f"no .dpkg-new/.dpkg-dist beside it {left if left else ''}")
        p = run(["runuser", "-u", "lancio", "--", "lancio-rt", "--config", CONFIG, "--check-config"])
        check("can can1" in p.stdout, f"the edited config is the one lancio-rt reads: {p.stdout.strip()}")
        m.apt("purge", "lancio-rt")
        check(not os.path.exists("/etc/lancio"), "purge: /etc/lancio is gone")
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("contents")
    c.add_argument("deb")
    c.add_argument("--kind", choices=["rt", "host"], required=True)
    c.add_argument("--version", required=True)
    c.add_argument("--arch", required=True)
    c.add_argument("--source", default=".")
    c.add_argument("--with-sim", action="store_true")
    sub.add_parser("lintian").add_argument("deb")
    q = sub.add_parser("qemu")
    q.add_argument("deb")
    q.add_argument("--version", required=True)
    i = sub.add_parser("install")
    i.add_argument("deb")
    i.add_argument("host_deb", nargs="?")
    i.add_argument("--version", required=True)
    u = sub.add_parser("upgrade")
    u.add_argument("deb")
    u.add_argument("--version", required=True)
    u.add_argument("--source", required=True)
    u.add_argument("--build", required=True)
    u.add_argument("--cmake-arg", action="append", default=[])
    a = ap.parse_args()
    if not Path(a.deb).is_file():
        print(f"FAILED: {a.deb} does not exist: run `make package` first")
        return 1
    try:
        return {"contents": cmd_contents, "lintian": cmd_lintian, "qemu": cmd_qemu, "install": cmd_install,
                "upgrade": cmd_upgrade}[a.cmd](a)
    except Failure as e:
        print(f"FAILED: {e}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
