//! Objects on the table, grasping and releasing them, and task success.
