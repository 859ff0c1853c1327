"""`petal generate -o DIR` writes a folder that compiles alone: gcc -c *.c and CMake, double
and float, with no include path and no -D; its README and CMakeLists carry no raw design text."""

import os
import shutil
import subprocess

import pytest

from petal.c_folder import markdown_code
from petal.cli import main
from petal.codegen import CodegenOptions, generate
from petal.runtime_files import RUNTIME_SOURCES, runtime_dir

from .conftest import make_design

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
CC = shutil.which("gcc") or shutil.which("cc")


@pytest.fixture(scope="module")
def cmake():
    found = shutil.which("cmake")
    if found is None:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail("CI=true but cmake is missing (.ci/run installs it)")
        pytest.skip("cmake missing")
    return found


def _folder(tmp_path, precision, design="sarkar-kar-3x3"):
    out = tmp_path / precision
    assert main(["generate", design, "-o", str(out), "--precision", precision]) == 0
    return out


@pytest.mark.parametrize("precision", ["double", "float"])
def test_folder_compiles_with_gcc_alone(tmp_path, precision):
    out = _folder(tmp_path, precision)
    sources = sorted(p.name for p in out.glob("*.c"))
    assert sources == ["petal_stepper.c", "sarkar_kar_3x3.c", "sarkar_kar_3x3_model.c"]
    flags = STRICT + (["-Wdouble-promotion"] if precision == "float" else [])
    proc = subprocess.run([CC, *flags, "-c", *sources], cwd=out, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert len(list(out.glob("*.o"))) == 3
    # the runtime files are copies, byte for byte
    for name in RUNTIME_SOURCES:
        assert (out / name).read_bytes() == (runtime_dir() / name).read_bytes()


@pytest.mark.parametrize("precision", ["double", "float"])
def test_folder_builds_with_cmake(tmp_path, cmake, precision):
    out = _folder(tmp_path, precision)
    build = tmp_path / "build"
    for cmd in ([cmake, "-S", str(out), "-B", str(build)], [cmake, "--build", str(build)]):
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (build / "libsarkar_kar_3x3.a").is_file()
    # the float option must match the folder's precision, else CMake refuses
    other = "ON" if precision == "double" else "OFF"
    proc = subprocess.run([cmake, "-S", str(out), "-B", str(tmp_path / "other"),
                           f"-DSARKAR_KAR_3X3_FLOAT={other}"], capture_output=True, text=True)
    assert proc.returncode != 0 and "regenerate it with" in proc.stderr


def test_mismatched_real_type_is_a_compile_error(tmp_path):
    out = _folder(tmp_path, "float")
    proc = subprocess.run([CC, *STRICT, "-DPETAL_REAL=double", "-c", "sarkar_kar_3x3_model.c"],
                          cwd=out, capture_output=True, text=True)
    assert proc.returncode != 0


def test_torque_law_alone_needs_only_its_two_files(tmp_path):
    out = _folder(tmp_path, "double")
    alone = tmp_path / "alone"
    alone.mkdir()
    for name in ("sarkar_kar_3x3.c", "sarkar_kar_3x3.h"):
        shutil.copy(out / name, alone / name)
    proc = subprocess.run([CC, *STRICT, "-c", "sarkar_kar_3x3.c"], cwd=alone,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    readme = (out / "README.md").read_text()
    assert "For the torque law alone only `sarkar_kar_3x3.c` and `sarkar_kar_3x3.h`" in readme


def test_readme_names_abi_sizes_hash_and_flags(paper):
    code = generate(paper, CodegenOptions(precision="float"))
    readme = code.folder()["README.md"].decode()
    assert paper.fingerprint() in readme
    assert "int sarkar_kar_3x3_control(sarkar_kar_3x3_real t" in readme
    assert "| 2n = 18 |" in readme and "n = 9" in readme and "297 reals" in readme
    assert "-std=c99 -Wall -Wextra -Werror -pedantic" in readme and "**float**" in readme


def test_hostile_design_name_stays_out_of_readme_and_cmake(tmp_path, cmake):
    name = "x` # owned <script>`) [a](b) | message(FATAL_ERROR boom) ${ENV{HOME}} *_"
    design = make_design([2, 2], name=name)
    code = generate(design, CodegenOptions(prefix="hostile"))
    files = code.folder()
    readme, lists = files["README.md"].decode(), files["CMakeLists.txt"].decode()
    assert "<script>" not in readme and "` # owned" not in readme and "](b)" not in readme
    assert "boom" not in lists and "owned" not in lists
    assert markdown_code(name) in readme
    shown = markdown_code(name)
    assert shown.count("`") == 2 and "\n" not in shown and "<U+0060>" in shown
    code.write(tmp_path / "src")
    proc = subprocess.run([cmake, "-S", str(tmp_path / "src"), "-B", str(tmp_path / "b")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_runtime_makefile_from_the_repository_root(tmp_path):
    """`make -f runtime/Makefile GEN=…` from the root: prefix and real type from the folder."""
    root = runtime_dir().parent
    out = _folder(tmp_path, "float")
    proc = subprocess.run(["make", "-s", "-f", "runtime/Makefile", f"GEN={out}",
                           f"OUT={tmp_path / 'lib'}"], cwd=root, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "lib" / "libsarkar_kar_3x3.a").is_file()
    proc = subprocess.run(["make", "-s", "-f", "runtime/Makefile"], cwd=root,
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "make -f runtime/Makefile GEN=" in proc.stderr


# Names that pass as C identifiers but break a build as file or target names (issue 25 H)

BUILD_BREAKING = ["all", "install", "help", "clean", "test", "ALL_BUILD", "stddef", "math",
                  "Math", "stdint", "string", "stdio", "limits", "features", "harness",
                  "startup", "semihost", "m", "c", "con"]


@pytest.mark.parametrize("name", BUILD_BREAKING)
def test_build_breaking_names_are_refused(tmp_path, capsys, name):
    """As a design name (petal check) and as --prefix (petal generate): exit 2, one line
    naming the key, nothing written."""
    path = tmp_path / "d.toml"
    path.write_text(make_design([2, 2], name="fine").to_toml().replace(
        'name = "fine"', f'name = "{name}"'))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("petal: error: name: ") and len(err.splitlines()) == 1
    assert "rename the design" in err and "Traceback" not in err
    out = tmp_path / "out"
    assert main(["generate", "sarkar-kar-3x3", "-o", str(out), "--prefix", name]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"petal: error: --prefix: '{name}' ") and len(err.splitlines()) == 1
    assert not out.exists()


def _unchecked_folder(tmp_path, monkeypatch, prefix):
    """The folder of `prefix` with the name check bypassed: what the refusal prevents."""
    import petal.codegen

    monkeypatch.setattr(petal.codegen, "check_c_prefix", lambda p, where: p)
    out = tmp_path / prefix
    generate(make_design([2, 2]), CodegenOptions(prefix=prefix)).write(out)
    return out


@pytest.mark.parametrize("prefix", ["math", "stddef"])
def test_a_header_named_like_the_c_library_breaks_the_build(tmp_path, monkeypatch, prefix):
    out = _unchecked_folder(tmp_path, monkeypatch, prefix)
    proc = subprocess.run([CC, *STRICT, "-I.", "-c", *sorted(p.name for p in out.glob("*.c"))],
                          cwd=out, capture_output=True, text=True)
    assert proc.returncode != 0


def test_a_reserved_target_name_breaks_cmake(tmp_path, monkeypatch, cmake):
    out = _unchecked_folder(tmp_path, monkeypatch, "all")
    proc = subprocess.run([cmake, "-S", str(out), "-B", str(tmp_path / "b")],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "reserved" in proc.stderr
