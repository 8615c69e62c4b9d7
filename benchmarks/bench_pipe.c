/* Benchmark (issue 30, item 18): what a block run in a child python3 over a pipe would cost
 * per FMI call, the alternative to loading libpython into the host.  A C parent (as fmusim or
 * any C host is) sends a request of 10 doubles to a child `python3` and waits for its reply of
 * 10 doubles, N times: the round trip of one call (fmi2SetReal, fmi2DoStep or fmi2GetReal),
 * without any model code.  A co-simulation step of a block needs at least one (all three
 * batched) and as built would need three.
 *
 *   gcc -O2 -o /tmp/bench_pipe benchmarks/bench_pipe.c && /tmp/bench_pipe [python3] [N]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include <sys/wait.h>

static const char *CHILD =
    "import os, sys\n"
    "r, w = int(sys.argv[1]), int(sys.argv[2])\n"
    "while True:\n"
    "    b = os.read(r, 80)\n"
    "    if not b: break\n"
    "    while len(b) < 80: b += os.read(r, 80 - len(b))\n"
    "    os.write(w, b)\n";

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    const char *python = argc > 1 ? argv[1] : "python3";
    long n = argc > 2 ? atol(argv[2]) : 100000;
    int down[2], up[2];
    if (pipe(down) || pipe(up)) { perror("pipe"); return 1; }
    pid_t pid = fork();
    if (pid == 0) {
        char r[16], w[16];
        snprintf(r, sizeof r, "%d", down[0]);
        snprintf(w, sizeof w, "%d", up[1]);
        close(down[1]); close(up[0]);
        execlp(python, python, "-c", CHILD, r, w, (char *)NULL);
        perror("exec"); _exit(127);
    }
    close(down[0]); close(up[1]);
    double msg[10] = {0}, reply[10];
    double med[5];
    for (int rep = 0; rep < 5; rep++) {
        double t0 = now();
        for (long i = 0; i < n; i++) {
            msg[0] = (double)i;
            if (write(down[1], msg, sizeof msg) != sizeof msg) { perror("write"); return 1; }
            size_t got = 0;
            while (got < sizeof reply) {
                ssize_t k = read(up[0], (char *)reply + got, sizeof reply - got);
                if (k <= 0) { perror("read"); return 1; }
                got += (size_t)k;
            }
        }
        med[rep] = (now() - t0) / n * 1e6;
    }
    close(down[1]);
    waitpid(pid, NULL, 0);
    qsort(med, 5, sizeof med[0], cmp);
    printf("round trip C -> %s -> C, 80 bytes each way: median %.2f us (of 5 x %ld; min %.2f, "
           "max %.2f)\n", python, med[2], n, med[0], med[4]);
    return 0;
}
