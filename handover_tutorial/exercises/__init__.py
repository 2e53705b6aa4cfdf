"""Checks behind the chapters' exercises: they look the student's function up and call it with their own inputs."""
