"""`python -m rtnav`: the `rtnav` command (rtnav.cli.main), for an environment without the
installed script."""

from rtnav.cli.main import app

if __name__ == "__main__":
    app(prog_name="rtnav")
