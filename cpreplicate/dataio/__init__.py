"""Contracts and I/O: params.yaml's schema (config), every file's schema (formats), atomic
files, torch.save's format without torch (torchfile), and the readers of the data tree
(rundata, rundirs). Imports only cpreplicate.errors and cpreplicate.task."""
