"""Build hooks: generate the gRPC stubs from the repository's proto/ at build time.

The stubs are never committed. `build_py` runs grpcio-tools' protoc on the contract
(`swarmgear/v1/*.proto` and the vendored `google/longrunning`, `google/rpc` files) and places the
modules under `swarmgear._pb`, rewriting their imports to stay package-local and registering their
descriptors in the package's own descriptor pool (`swarmgear._pb._pool`), so they coexist with
googleapis-common-protos' `google.longrunning` and `google.rpc` in one process.

The contract is looked up in order: `$SWARMGEAR_PROTO_DIR`, `_proto/` next to this file (an sdist
carries a copy there), then `../../proto` (a checkout of the repository).
"""

import os
import pathlib
import re
import shutil
import tempfile

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

HERE = pathlib.Path(__file__).resolve().parent
CONTRACT = [
    "swarmgear/v1/swarmgear.proto",
    "swarmgear/v1/studies.proto",
    "google/longrunning/operations.proto",
    "google/rpc/status.proto",
]
EXTRA = ["google/rpc/error_details.proto"]
PACKAGE = "swarmgear._pb"


def proto_dir() -> pathlib.Path:
    """The directory holding the contract, or a clear error naming where it looked."""
    candidates = []
    if os.environ.get("SWARMGEAR_PROTO_DIR"):
        candidates.append(pathlib.Path(os.environ["SWARMGEAR_PROTO_DIR"]))
    candidates += [HERE / "_proto", HERE.parent.parent / "proto"]
    for c in candidates:
        if all((c / f).is_file() for f in CONTRACT):
            return c
    raise RuntimeError(
        "swarmgear: cannot find the proto contract (swarmgear/v1/*.proto) in "
        + ", ".join(str(c) for c in candidates)
        + "; set SWARMGEAR_PROTO_DIR to the repository's proto/ directory"
    )


def rewrite(text: str) -> str:
    """Makes a generated module package-local: imports and descriptor pool."""
    text = re.sub(
        r"^from (google\.longrunning|google\.rpc|swarmgear\.v1) import",
        rf"from {PACKAGE}.\1 import",
        text,
        flags=re.M,
    )
    if "_descriptor_pool.Default()" in text:
        text = text.replace("_descriptor_pool.Default()", "_swarmgear_pool.POOL")
        text = re.sub(
            r"^(_sym_db = _symbol_database\.Default\(\))$",
            rf"\1\nfrom {PACKAGE} import _pool as _swarmgear_pool",
            text,
            count=1,
            flags=re.M,
        )
    return text


def generate(out_root: pathlib.Path) -> None:
    """Runs protoc into a temporary tree, then rewrites the modules into `out_root/swarmgear/_pb`."""
    from grpc_tools import protoc  # a build requirement (pyproject.toml)

    src = proto_dir()
    include = pathlib.Path(protoc.__file__).parent / "_proto"
    with tempfile.TemporaryDirectory(prefix="swarmgear-protoc-") as tmp:
        for files, root in ((CONTRACT, src), (EXTRA, HERE / "extra_proto")):
            args = [
                "grpc_tools.protoc",
                f"-I{root}",
                f"-I{src}",
                f"-I{include}",
                f"--python_out={tmp}",
                f"--pyi_out={tmp}",
                f"--grpc_python_out={tmp}",
                *files,
            ]
            if protoc.main(args) != 0:
                raise RuntimeError(f"swarmgear: protoc failed on {files} from {root}")
        dest = out_root / "swarmgear" / "_pb"
        for path in pathlib.Path(tmp).rglob("*"):
            if path.suffix not in (".py", ".pyi"):
                continue
            rel = path.relative_to(tmp)
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(rewrite(path.read_text()))
        # Every generated directory is a regular package.
        for d in [p for p in dest.rglob("*") if p.is_dir()]:
            (d / "__init__.py").touch()


class BuildPyWithStubs(build_py):
    """build_py that also generates the stubs (into the source tree for editable installs)."""

    def run(self):
        super().run()
        generate(HERE if getattr(self, "editable_mode", False) else pathlib.Path(self.build_lib))

    def get_outputs(self, include_bytecode=True):
        # Lets setuptools' editable/wheel machinery know about the generated files.
        outputs = list(super().get_outputs(include_bytecode))
        base = HERE if getattr(self, "editable_mode", False) else pathlib.Path(self.build_lib)
        outputs += [str(p) for p in (base / "swarmgear" / "_pb").rglob("*.py*") if p.is_file()]
        return outputs


class SdistWithProto(sdist):
    """sdist that carries a copy of the contract in `_proto/`, so a wheel builds from it alone."""

    def make_release_tree(self, base_dir, files):
        super().make_release_tree(base_dir, files)
        src = proto_dir()
        for rel in CONTRACT:
            target = pathlib.Path(base_dir) / "_proto" / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / rel, target)


setup(cmdclass={"build_py": BuildPyWithStubs, "sdist": SdistWithProto})
