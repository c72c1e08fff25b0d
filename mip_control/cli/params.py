"""``mip params``: every node's parameters, from the node tables (the one source of defaults).

``mip params`` lists what each node runs with for ``--config``/``--set`` (value, and the
default where it differs); ``mip params --markdown`` prints the reference of all tables
and model parameters (:func:`mip_control.reference.parameters_markdown`), which is
``docs/parameters.md``; ``mip params --interface`` the interface reference (topics,
services, frames, QoS, conventions, diagnostics keys:
:func:`mip_control.reference.interface_markdown`), which is ``docs/interface.md``.
"""
from __future__ import annotations

import argparse

from mip_control.config import format_value, load_config, node_specs
from mip_control.parameters.tables import NODE_TABLES
from mip_control.reference import interface_markdown, parameters_markdown, value_text

__all__ = ['add_params_arguments', 'params_main']


def add_params_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mip params``."""
    parser.add_argument('--node', choices=tuple(NODE_TABLES), default=None,
                        help='one node only (default: all four)')
    parser.add_argument('--markdown', action='store_true',
                        help='the reference of every table (defaults, units, ranges) as '
                             'Markdown: docs/parameters.md')
    parser.add_argument('--interface', action='store_true',
                        help='the interface reference (topics, types, QoS, services, frames, '
                             'conventions, diagnostics keys) as Markdown: docs/interface.md')

def params_main(args: argparse.Namespace) -> int:
    """Handler of ``mip params``."""
    if args.markdown:
        print(parameters_markdown(), end='')
        return 0
    if args.interface:
        print(interface_markdown(), end='')
        return 0
    cfg = load_config(args.config, args.set)
    nodes = [args.node] if args.node else list(NODE_TABLES)
    print(f'mip params: {cfg.source}')
    for node in nodes:
        values = cfg.node_params(node)
        specs = node_specs(node, cfg.model_name(node))
        print(f'\n{node}:')
        width = max(len(n) for n in specs)
        for name, spec in specs.items():
            value = values.get(name)
            note = '' if spec.required or value == spec.default else \
                f'   (default {value_text(spec.default)})'
            unit = f' {spec.unit}' if spec.unit else ''
            print(f'  {name:<{width}}  {format_value(value)}{unit}{note}')
    return 0
