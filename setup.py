"""Everything is in pyproject.toml except one file: ``rhyme_gym.pth`` at the root of
site-packages (it registers the Gymnasium environment at start-up; see ``rhyme_gym.py``).
setuptools has no declarative way to install a file there, in a regular or an editable
(PEP 660) wheel, so both wheel builds add it here."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.editable_wheel import editable_wheel

PTH = "rhyme_gym.pth"
PTH_LINE = "import rhyme_gym; rhyme_gym.install()\n"  # a .pth line that starts with "import" runs


class build_py_with_pth(build_py):
    """A regular wheel: the .pth beside the packages in build_lib (the wheel's root)."""

    def run(self) -> None:
        super().run()
        if not self.editable_mode:
            (Path(self.build_lib) / PTH).write_text(PTH_LINE)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        extra = [] if self.editable_mode else [str(Path(self.build_lib) / PTH)]
        return [*super().get_outputs(include_bytecode), *extra]


class editable_wheel_with_pth(editable_wheel):
    """An editable wheel: append the .pth to the wheel setuptools made (RECORD updated)."""

    def _create_wheel_file(self, bdist_wheel):  # noqa: ANN001 - setuptools' signature
        from wheel.wheelfile import WheelFile

        path = super()._create_wheel_file(bdist_wheel)
        with WheelFile(path, "a") as wheel:
            wheel.writestr(PTH, PTH_LINE)
        return path


setup(cmdclass={"build_py": build_py_with_pth, "editable_wheel": editable_wheel_with_pth})
