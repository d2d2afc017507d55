"""What a process knows of its host: the machine a benchmark ran on, resident memory, and the
watch that ends a child process when its parent is gone."""
