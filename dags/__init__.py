"""DAG definitions: ``dags/<name>.py`` defines ``dag``; ``motionpipe run --dag <name>`` runs it."""
