"""The application layer: config schemas, model and refiner loading by name, the task runner
and the tasks.
"""
