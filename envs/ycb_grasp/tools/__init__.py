"""The command-line tools built on the env: closed-loop evaluation (``evaluate``, over ``episodes``,
``records`` and ``report``), BOP dataset rendering (``render_dataset``), speed benchmark (``bench``),
demo GIF (``demo``), asset download (``download``) and where the first two run (``backends``: local
processes or Ray actors).

Each tool's argparse part is its ``*_cli`` module (``download`` holds its own), registered by
:mod:`ycb_grasp.cli`; the ``*_cli`` modules import no MuJoCo or torch, so ``ycb-grasp --help`` stays fast.
Modules are imported on use (nothing here).
"""
