/* The two services a standalone test runner needs from its platform: text
 * output and nothing else (the exit status is main's return value; on the
 * Cortex-M4F the startup code passes it to the host by semihosting). */
#ifndef RUNNER_IO_H
#define RUNNER_IO_H

/** Write a NUL-terminated string to the test log (no newline added). */
void runner_write(const char *s);

#endif
