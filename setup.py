"""Build hook (the rest of the project's metadata is pyproject.toml): a wheel carries the top-level ``sweeps/`` and
``baselines/zoo.yaml`` as package data under ``ulrzoo/_project/``, so a non-editable install finds ``+sweep=NAME``
and the zoo (``ulrzoo.config.compose.project_file``). A checkout (editable install, tests) reads them in place."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

PROJECT_FILES = ("sweeps", "baselines/zoo.yaml")


class BuildPyWithProjectFiles(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        target = Path(self.build_lib) / "ulrzoo" / "_project"
        for name in PROJECT_FILES:
            source, dest = Path(name), target / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            if source.is_dir():
                shutil.copytree(source, dest, dirs_exist_ok=True)
            else:
                shutil.copy2(source, dest)


setup(cmdclass={"build_py": BuildPyWithProjectFiles})
