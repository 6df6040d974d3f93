"""Whether a SpiNNaker board is configured. Self-contained on purpose: the
generated deployment script embeds this very function (``inspect.getsource``),
so that it runs without snn-compile installed and both agree."""

from pathlib import Path


def board_configured():
    """True if the first .spynnaker.cfg sPyNNaker would read names a real machine
    (machine_name, spalloc_server or remote_spinnaker_url) and is not virtual."""
    import configparser
    import os

    for place in (os.environ.get("XDG_CONFIG_HOME"), str(Path.home() / ".config"), str(Path.home()), "."):
        cfg = Path(place) / ".spynnaker.cfg" if place else None
        if cfg is None or not cfg.is_file():
            continue
        c = configparser.ConfigParser()
        c.read(cfg)
        if not c.has_section("Machine"):
            continue
        m = c["Machine"]
        if str(m.get("virtual_board", "False")).strip().lower() == "true":
            return False
        if any(str(m.get(k, "None")).strip() not in ("", "None")
               for k in ("machine_name", "spalloc_server", "remote_spinnaker_url")):
            return True
    return False
