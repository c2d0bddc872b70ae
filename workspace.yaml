load_from:
  - python_module:
      module_name: pipeline.definitions
      working_directory: .
