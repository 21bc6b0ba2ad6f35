"""Network access for packages: reading a remote package by HTTP Range (httpx lives here)."""

from arfsec.client.range_file import HttpRangeFile

__all__ = ["HttpRangeFile"]
