"""``smric plugins``: what plants, controllers and transports are available, and from where."""

from __future__ import annotations

import click

from smric_cli import registry


@click.command()
def plugins() -> None:
    """List plants, controllers and transports with their origin (built-in or plugin)."""
    for kind in registry.KINDS:
        entries = registry.available(kind)
        click.echo(f"{kind}:")
        if not entries:
            click.echo("  (none registered)")
        width = max((len(n) for n in entries), default=0)
        for name, origin in entries.items():
            click.echo(f"  {name:<{width}}  {origin}")
