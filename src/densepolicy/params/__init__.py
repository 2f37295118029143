"""The params chain: a params file read with the files it extends (`files`), parsed into typed sections and
checked across them (`settings`), and described to editors as a JSON Schema (`json_schema`)."""
