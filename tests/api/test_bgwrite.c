/* test_bgwrite.c -- [output] write = background (issue 26 item 5): the writer thread writes
 * the same frames as the step would, the queue bound and its wait, errors reaching the next
 * call and the log, destroy finishing the queue, disk full and file size limit (SIGXFSZ on
 * the writer thread), a process killed with frames queued, fork, the thread's signal mask,
 * the memory budget counting the queue, the params keys. */
#define _GNU_SOURCE
#include "check.h"
#include "files.h"
#include "testing.h"
#include "exr_read.h"
#include "insitu.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <sys/mount.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static char dir[512];

static void fresh_dir(const char *name)
{
    snprintf(dir, sizeof dir, "%s/bgwrite_%s_%d", INSITU_TEST_TMP, name, (int)getpid());
    mkdir(INSITU_TEST_TMP, 0777);
    mkdir(dir, 0777);
}

static void frame_path(char *out, size_t n, const char *d, int step)
{
    snprintf(out, n, "%s/f_%04d.exr", d, step);
}

/* What the log callback saw, joined by newlines. */
static char log_text[1 << 16];
static void log_fn(void *user, insitu_log_level level, const char *msg)
{
    (void)user;
    (void)level;
    size_t n = strlen(log_text);
    snprintf(log_text + n, sizeof log_text - n, "%s\n", msg);
}

static insitu_result try_make(const char *out_dir, int w, int h, const char *extra, insitu_context **out)
{
    char text[4096];
    snprintf(text, sizeof text,
             "[output]\ndirectory = %s\npattern = f_{step}.exr\nstep_digits = 4\npixel_type = float\n"
             "compression = none\n%s\n"
             "[camera main]\nposition = 0.5, 0.5, 3\nlook_at = 0.5, 0.5, 0.5\nwidth = %d\nheight = %d\n"
             "[grid]\nopacity = 0:0, 1:8\n[particles]\nsigma = 40\n",
             out_dir, extra ? extra : "", w, h);
    insitu_desc d = {0};
    d.params_text = text;
    d.params_name = "bgwrite.ini";
    d.log = log_fn;
    *out = NULL;
    return insitu_create(&d, out);
}

static insitu_context *make(const char *out_dir, int w, int h, const char *extra)
{
    insitu_context *ctx = NULL;
    insitu_result r = try_make(out_dir, w, h, extra, &ctx);
    CHECK_MSG(r == INSITU_OK, "%s", insitu_last_error(NULL));
    return ctx;
}

static float field[16 * 16 * 16];
static double px_[40], py_[40], pz_[40];

static insitu_result full_step(insitu_context *ctx, int64_t step)
{
    for (int i = 0; i < 16 * 16 * 16; ++i)
        field[i] = (float)((i + step) % 16) / 16.0f;
    insitu_grid g;
    memset(&g, 0, sizeof g);
    g.dims[0] = g.dims[1] = g.dims[2] = 16;
    for (int a = 0; a < 3; ++a) {
        g.spacing[a] = 1.0 / 16;
        g.origin[a] = 0.5 / 16;
    }
    g.dtype = INSITU_FLOAT32;
    g.values = field;
    for (int i = 0; i < 40; ++i) {
        px_[i] = 0.2 + 0.6 * (double)((i * 37) % 40) / 40.0;
        py_[i] = 0.2 + 0.6 * (double)((i * 11 + step) % 40) / 40.0;
        pz_[i] = 0.2 + 0.6 * (double)((i * 23) % 40) / 40.0;
    }
    insitu_particles p;
    memset(&p, 0, sizeof p);
    p.count = 40;
    p.position_dtype = INSITU_FLOAT64;
    p.x = px_;
    p.y = py_;
    p.z = pz_;
    p.constant_radius = 0.05;
    insitu_result r = insitu_set_grid(ctx, &g);
    if (r != INSITU_OK)
        return r;
    if ((r = insitu_set_particles(ctx, &p)) != INSITU_OK)
        return r;
    return insitu_step(ctx, step, 0.1 * (double)step);
}

/* The writer thread writes the frames the step writes itself: the same pixels, bit for bit. */
static void frames_match_foreground(void)
{
    fresh_dir("match");
    char fg[700], bg[700];
    snprintf(fg, sizeof fg, "%s/fg", dir);
    snprintf(bg, sizeof bg, "%s/bg", dir);
    insitu_context *a = make(fg, 40, 30, NULL);
    insitu_context *b = make(bg, 40, 30, "write = background\nqueue = 3");
    if (!a || !b)
        return;
    CHECK_MSG(strstr(log_text, "background writer thread"), "log: %s", log_text);
    for (int s = 1; s <= 4; ++s) {
        CHECK_EQ_INT(full_step(a, s), INSITU_OK);
        CHECK_EQ_INT(full_step(b, s), INSITU_OK);
        insitu_step_stats st;
        CHECK_EQ_INT(insitu_get_step_stats(b, &st), INSITU_OK);
        CHECK_EQ_INT(st.frames_written, 1);
    }
    insitu_destroy(&a);
    insitu_destroy(&b);
    for (int s = 1; s <= 4; ++s) {
        char f[800], g[800];
        frame_path(f, sizeof f, fg, s);
        frame_path(g, sizeof g, bg, s);
        insitu__exr_readback ra, rb;
        insitu__msg m = {{0}};
        memset(&ra, 0, sizeof ra);
        memset(&rb, 0, sizeof rb);
        CHECK_MSG(insitu__exr_read(f, &ra, &m) == INSITU_OK, "%s", m.text);
        CHECK_MSG(insitu__exr_read(g, &rb, &m) == INSITU_OK, "%s", m.text);
        /* the same header but for insitu.params (the background one says write = background) */
        CHECK_EQ_INT(rb.width, 40);
        CHECK_EQ_INT(rb.height, 30);
        CHECK_EQ_INT(rb.channel_count, ra.channel_count);
        CHECK_EQ_INT(rb.step, s);
        CHECK(rb.time == ra.time);
        CHECK(!memcmp(ra.world_to_ndc, rb.world_to_ndc, sizeof ra.world_to_ndc));
        CHECK(rb.params_text && strstr(rb.params_text, "write = background"));
        CHECK(rb.camera_name && ra.camera_name && !strcmp(ra.camera_name, rb.camera_name));
        size_t differ = 0;
        for (int c = 0; c < ra.channel_count && c < rb.channel_count; ++c) {
            CHECK(!strcmp(ra.channel_names[c], rb.channel_names[c]));
            if (ra.channel_data[c] && rb.channel_data[c])
                for (int i = 0; i < 40 * 30; ++i)
                    differ += memcmp(&ra.channel_data[c][i], &rb.channel_data[c][i], sizeof(float)) != 0;
        }
        CHECK_MSG(differ == 0, "step %d: %zu channel values differ", s, differ);
        insitu__exr_readback_free(&ra);
        insitu__exr_readback_free(&rb);
    }
    CHECK_EQ_INT(count_files(bg, NULL), 4);
}

/* queue = 1 and a slow writer: the second step waits for room and says so in the log;
 * insitu_destroy right after the last step still writes every queued frame, whole. */
static void queue_full_waits(void)
{
    fresh_dir("wait");
    insitu_context *ctx = make(dir, 32, 24, "write = background\nqueue = 1");
    if (!ctx)
        return;
    insitu__writer_set_delay_ms(300);
    log_text[0] = '\0';
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_OK);
    CHECK_MSG(strstr(log_text, "step 2, camera main: the background writer holds [output] queue = 1 frames: "
                               "the step waited"), "log: %s", log_text);
    CHECK_MSG(!strstr(log_text, "step 1, camera main: the background"), "log: %s", log_text);
    insitu_destroy(&ctx);
    insitu__writer_set_delay_ms(0);
    CHECK_EQ_INT(count_files(dir, NULL), 2);
    CHECK_EQ_INT(count_files(dir, ".tmp"), 0);
}

static void destroy_finishes_queue(void)
{
    fresh_dir("destroy");
    insitu_context *ctx = make(dir, 32, 24, "write = background\nqueue = 4");
    if (!ctx)
        return;
    insitu__writer_set_delay_ms(150);
    for (int s = 1; s <= 4; ++s)
        CHECK_EQ_INT(full_step(ctx, s), INSITU_OK);
    CHECK_LE(count_files(dir, NULL), 1); /* most are still queued */
    insitu_destroy(&ctx);
    CHECK(ctx == NULL);
    insitu__writer_set_delay_ms(0);
    CHECK_EQ_INT(count_files(dir, NULL), 4);
    CHECK_EQ_INT(count_files(dir, ".tmp"), 0);
    for (int s = 1; s <= 4; ++s) {
        char f[700];
        frame_path(f, sizeof f, dir, s);
        struct stat sb;
        CHECK_MSG(stat(f, &sb) == 0 && sb.st_size > 32 * 24 * 16, "%s", f);
    }
}

/* A background write that fails (the folder gone) is returned by the next call, naming the
 * frame, and logged; with skip_frame the call after that works again. */
static void error_next_call(void)
{
    fresh_dir("error");
    char out[700], moved[700];
    snprintf(out, sizeof out, "%s/out", dir);
    snprintf(moved, sizeof moved, "%s/moved", dir);
    insitu_context *ctx = make(out, 16, 12, "write = background");
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    CHECK(insitu__context_writer_drain(ctx));
    CHECK(rename(out, moved) == 0);
    log_text[0] = '\0';
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_OK); /* queued: the step does not wait for the disk */
    CHECK(insitu__context_writer_drain(ctx));
    CHECK_EQ_INT(full_step(ctx, 3), INSITU_ERR_IO);
    const char *e = insitu_last_error(ctx);
    CHECK_MSG(strstr(e, "step 2, camera main: background write failed") && strstr(e, "f_0002.exr"), "'%s'", e);
    CHECK_MSG(strstr(log_text, "step 2, camera main: background write failed"), "log: %s", log_text);
    CHECK(rename(moved, out) == 0);
    CHECK_EQ_INT(full_step(ctx, 4), INSITU_OK);
    CHECK(insitu__context_writer_drain(ctx));
    CHECK_EQ_INT(full_step(ctx, 5), INSITU_OK);
    insitu_destroy(&ctx);
    CHECK_EQ_INT(count_files(out, NULL), 3); /* 1, 4, 5 */
    CHECK_EQ_INT(count_files(out, ".tmp"), 0);
}

/* on_error = disable: two failed background writes, one error counting both, then disabled. */
static void error_disable(void)
{
    fresh_dir("disable");
    char out[700], moved[700];
    snprintf(out, sizeof out, "%s/out", dir);
    snprintf(moved, sizeof moved, "%s/moved", dir);
    insitu_context *ctx = make(out, 16, 12, "write = background\nqueue = 3\non_error = disable");
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    CHECK(insitu__context_writer_drain(ctx));
    CHECK(rename(out, moved) == 0);
    insitu__writer_set_delay_ms(100);
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_OK);
    CHECK_EQ_INT(full_step(ctx, 3), INSITU_OK);
    CHECK(insitu__context_writer_drain(ctx));
    insitu__writer_set_delay_ms(0);
    CHECK(rename(moved, out) == 0);
    log_text[0] = '\0';
    CHECK_EQ_INT(full_step(ctx, 4), INSITU_ERR_IO);
    const char *e = insitu_last_error(ctx);
    CHECK_MSG(strstr(e, "step 2, camera main: background write failed") &&
              strstr(e, "2 frame(s) failed in all since the last call, the last: step 3"), "'%s'", e);
    CHECK_MSG(strstr(log_text, "insitu disabled (on_error = disable)"), "log: %s", log_text);
    CHECK_EQ_INT(full_step(ctx, 5), INSITU_ERR_DISABLED);
    insitu_destroy(&ctx);
    CHECK_EQ_INT(count_files(out, NULL), 1);
    CHECK_EQ_INT(count_files(out, ".tmp"), 0);
}

/* An output full while frames wait: run `fill` (fills the disk or lowers the file size
 * limit) after frame 1, then step 2 fails on the writer thread, the next call reports it,
 * frame 1 is intact, nothing partial is left; `unfill` and frame 4 is written. */
static void write_failure_child(const char *out, void (*fill)(const char *), void (*unfill)(const char *),
                                int want_errno)
{
    insitu_context *ctx = make(out, 64, 64, "write = background\nqueue = 2");
    if (!ctx)
        return;
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    CHECK(insitu__context_writer_drain(ctx));
    char f1[800], f2[800], f4[800];
    frame_path(f1, sizeof f1, out, 1);
    frame_path(f2, sizeof f2, out, 2);
    frame_path(f4, sizeof f4, out, 4);
    size_t n1 = 0;
    unsigned char *b1 = slurp(f1, &n1);
    CHECK_MSG(b1 && n1 > 64 * 64 * 16, "frame 1 of %zu bytes", n1);
    fill(out);
    int before = count_files(out, NULL);
    CHECK_EQ_INT(full_step(ctx, 2), INSITU_OK);
    CHECK(insitu__context_writer_drain(ctx));
    CHECK_EQ_INT(full_step(ctx, 3), INSITU_ERR_IO);
    const char *e = insitu_last_error(ctx);
    CHECK_MSG(strstr(e, "step 2, camera main: background write failed") && strstr(e, strerror(want_errno)), "'%s'", e);
    CHECK(access(f2, F_OK) != 0);
    CHECK_EQ_INT(count_files(out, ".tmp"), 0);
    CHECK_EQ_INT(count_files(out, NULL), before);
    CHECK(same_bytes(b1, n1, f1));
    unfill(out);
    CHECK_EQ_INT(full_step(ctx, 4), INSITU_OK);
    insitu_destroy(&ctx);
    CHECK_EQ_INT(access(f4, F_OK), 0);
    CHECK(same_bytes(b1, n1, f1));
    CHECK_EQ_INT(count_files(out, ".tmp"), 0);
    free(b1);
}

static struct rlimit saved_fsize;
static void fsize_fill(const char *out)
{
    (void)out;
    struct rlimit rl;
    CHECK(getrlimit(RLIMIT_FSIZE, &saved_fsize) == 0);
    rl = saved_fsize;
    rl.rlim_cur = 20000;
    CHECK(setrlimit(RLIMIT_FSIZE, &rl) == 0);
}
static void fsize_unfill(const char *out)
{
    (void)out;
    CHECK(setrlimit(RLIMIT_FSIZE, &saved_fsize) == 0);
}

static void disk_fill(const char *out)
{
    char filler[800];
    snprintf(filler, sizeof filler, "%s/filler", out);
    int fd = open(filler, O_WRONLY | O_CREAT | O_TRUNC, 0666);
    CHECK(fd >= 0);
    static char block[4096];
    size_t filled = 0;
    while (fd >= 0 && write(fd, block, sizeof block) == (ssize_t)sizeof block)
        filled += sizeof block;
    if (fd >= 0)
        close(fd);
    CHECK(filled > 0);
}
static void disk_unfill(const char *out)
{
    char filler[800];
    snprintf(filler, sizeof filler, "%s/filler", out);
    CHECK(unlink(filler) == 0);
}

static int run_child(void (*fn)(void))
{
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        fn();
        fflush(NULL);
        _exit(check_failures ? 1 : 0);
    }
    int status = 0;
    CHECK(waitpid(pid, &status, 0) == pid);
    if (WIFEXITED(status) && WEXITSTATUS(status) == 77)
        return 77;
    CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) == 0, "child: %s %d",
              WIFSIGNALED(status) ? "killed by signal" : "exit status",
              WIFSIGNALED(status) ? WTERMSIG(status) : WEXITSTATUS(status));
    return 0;
}

/* RLIMIT_FSIZE with SIGXFSZ at its default action (which ends the process): the writer
 * thread's write fails with EFBIG and the process lives. */
static void fsize_child(void)
{
    struct sigaction dfl;
    memset(&dfl, 0, sizeof dfl);
    dfl.sa_handler = SIG_DFL;
    sigemptyset(&dfl.sa_mask);
    CHECK(sigaction(SIGXFSZ, &dfl, NULL) == 0);
    write_failure_child(dir, fsize_fill, fsize_unfill, EFBIG);
}

static void file_size_limit(void)
{
    fresh_dir("fsize");
    run_child(fsize_child);
}

/* ENOSPC on a 512 KiB tmpfs in a private mount namespace; without CAP_SYS_ADMIN, a full
 * output is made with RLIMIT_FSIZE instead (EFBIG), and the case says so. */
static void disk_full_child(void)
{
    char mnt[700];
    snprintf(mnt, sizeof mnt, "%s/tmpfs", dir);
    CHECK(mkdir(mnt, 0777) == 0);
    int err = mount_small_tmpfs(mnt);
    if (err != 0) {
        printf("disk_full: cannot mount a tmpfs here (%s): the output is filled with RLIMIT_FSIZE instead\n",
               strerror(err));
        write_failure_child(mnt, fsize_fill, fsize_unfill, EFBIG);
        return;
    }
    write_failure_child(mnt, disk_fill, disk_unfill, ENOSPC);
    umount(mnt);
}

static void disk_full(void)
{
    fresh_dir("diskfull");
    run_child(disk_full_child);
}

/* A process killed (SIGKILL) while the writer holds frames, one of them half-way (its
 * temporary file complete, not yet renamed): no frame file but whole ones, frame 1 intact,
 * and the next create in that folder removes the dead writer's temporary file. */
static void killed_child(int fd)
{
    insitu_context *ctx = make(dir, 64, 64, "write = background\nqueue = 3");
    if (!ctx)
        _exit(1);
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    CHECK(insitu__context_writer_drain(ctx));
    insitu__exr_set_rename_delay_ms(60000);
    for (int s = 2; s <= 4; ++s)
        CHECK_EQ_INT(full_step(ctx, s), INSITU_OK);
    char c = check_failures ? 'F' : 'Q';
    CHECK(write(fd, &c, 1) == 1);
    for (;;)
        pause();
}

static void killed_mid_queue(void)
{
    fresh_dir("killed");
    int p[2];
    CHECK(pipe(p) == 0);
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        close(p[0]);
        killed_child(p[1]);
        _exit(1);
    }
    close(p[1]);
    char c = 0;
    CHECK_EQ_INT(read(p[0], &c, 1), 1);
    close(p[0]);
    CHECK_MSG(c == 'Q', "child reported '%c'", c);
    char f1[700];
    frame_path(f1, sizeof f1, dir, 1);
    size_t n1 = 0;
    unsigned char *b1 = slurp(f1, &n1);
    /* wait until the writer has frame 2's temporary file complete and sleeps before rename */
    for (int i = 0; i < 1000 && count_files(dir, ".tmp") < 1; ++i)
        usleep(10000);
    CHECK_EQ_INT(count_files(dir, ".tmp"), 1);
    CHECK(kill(pid, SIGKILL) == 0);
    int status = 0;
    CHECK(waitpid(pid, &status, 0) == pid);
    CHECK(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
    CHECK_EQ_INT(count_files(dir, ".exr"), 2); /* f_0001.exr and the temporary file */
    CHECK_EQ_INT(count_files(dir, "f_0001.exr"), 1);
    for (int s = 2; s <= 4; ++s) {
        char f[700];
        frame_path(f, sizeof f, dir, s);
        CHECK_MSG(access(f, F_OK) != 0, "%s exists", f);
    }
    CHECK(b1 && n1 > 64 * 64 * 16 && same_bytes(b1, n1, f1));
    free(b1);
    /* a dead writer's temporary file is removed once it is older than 120 s: make it so */
    DIR *dp = opendir(dir);
    struct dirent *e;
    while (dp && (e = readdir(dp))) {
        if (!strstr(e->d_name, ".tmp."))
            continue;
        char t[1200];
        snprintf(t, sizeof t, "%s/%s", dir, e->d_name);
        struct timeval tv[2];
        gettimeofday(&tv[0], NULL);
        tv[0].tv_sec -= 600;
        tv[1] = tv[0];
        CHECK(utimes(t, tv) == 0);
    }
    if (dp)
        closedir(dp);
    insitu_context *ctx = make(dir, 64, 64, "write = background");
    CHECK_EQ_INT(count_files(dir, ".tmp"), 0);
    CHECK_EQ_INT(count_files(dir, NULL), 1);
    insitu_destroy(&ctx);
}

/* A fork() child must not touch the parent's writer: its calls return INSITU_ERR_FORKED and
 * its insitu_destroy returns (it would hang joining a thread the child does not have). */
static insitu_context *fork_ctx;
static void forked_child(void)
{
    alarm(20);
    CHECK_EQ_INT(full_step(fork_ctx, 3), INSITU_ERR_FORKED);
    insitu_destroy(&fork_ctx);
    CHECK(fork_ctx == NULL);
}

static void fork_child(void)
{
    fresh_dir("fork");
    fork_ctx = make(dir, 32, 24, "write = background\nqueue = 2");
    if (!fork_ctx)
        return;
    insitu__writer_set_delay_ms(200); /* the parent's writer is busy (holds its lock now and then) */
    CHECK_EQ_INT(full_step(fork_ctx, 1), INSITU_OK);
    CHECK_EQ_INT(full_step(fork_ctx, 2), INSITU_OK);
    run_child(forked_child);
    insitu__writer_set_delay_ms(0);
    CHECK_EQ_INT(full_step(fork_ctx, 4), INSITU_OK);
    insitu_destroy(&fork_ctx);
    CHECK_EQ_INT(count_files(dir, NULL), 3);
    CHECK_EQ_INT(count_files(dir, ".tmp"), 0);
}

/* The writer thread (named insitu-writer) blocks every signal, whatever the caller's mask
 * was when insitu_create started it. */
static void thread_blocks_signals(void)
{
    fresh_dir("signals");
    sigset_t none, old;
    sigemptyset(&none);
    CHECK(pthread_sigmask(SIG_SETMASK, &none, &old) == 0);
    insitu_context *ctx = make(dir, 16, 12, "write = background");
    if (!ctx)
        return;
    int found = 0;
    DIR *dp = opendir("/proc/self/task");
    struct dirent *e;
    while (dp && (e = readdir(dp))) {
        if (e->d_name[0] == '.')
            continue;
        char path[300], comm[64] = "";
        snprintf(path, sizeof path, "/proc/self/task/%s/comm", e->d_name);
        FILE *f = fopen(path, "r");
        if (!f)
            continue;
        if (!fgets(comm, sizeof comm, f))
            comm[0] = '\0';
        fclose(f);
        if (strncmp(comm, "insitu-writer", 13))
            continue;
        found++;
        snprintf(path, sizeof path, "/proc/self/task/%s/status", e->d_name);
        f = fopen(path, "r");
        char line[256];
        unsigned long long blk = 0;
        while (f && fgets(line, sizeof line, f))
            if (!strncmp(line, "SigBlk:", 7))
                blk = strtoull(line + 7, NULL, 16);
        if (f)
            fclose(f);
        /* every signal but SIGKILL and SIGSTOP, which cannot be blocked, and the two the C
         * library keeps for itself (32 and 33) */
        unsigned long long want = 0xfffffffe7ffbfeffULL;
        CHECK_MSG((blk & want) == want, "writer thread SigBlk %016llx, want all of %016llx", blk, want);
    }
    if (dp)
        closedir(dp);
    CHECK_EQ_INT(found, 1);
    CHECK_EQ_INT(full_step(ctx, 1), INSITU_OK);
    insitu_destroy(&ctx);
    CHECK_EQ_INT(count_files(dir, NULL), 1);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
}

/* At create, the memory budget counts the frames the queue may hold: a budget that one
 * 512x512 frame fits fails with queue = 16, naming the queue. */
static void memory_budget_counts_queue(void)
{
    fresh_dir("budget");
    /* a 512x512 float frame with Z: 20 bytes a pixel, 5 MiB; with llvmpipe's render targets
     * and the readback a foreground frame needs under 40 MiB */
    insitu__set_memory_budget((uint64_t)48 << 20);
    insitu_context *ctx = NULL;
    CHECK_EQ_INT(try_make(dir, 512, 512, "write = background\nqueue = 1", &ctx), INSITU_OK);
    insitu_destroy(&ctx);
    insitu_result r = try_make(dir, 512, 512, "write = background\nqueue = 16", &ctx);
    CHECK_EQ_INT(r, INSITU_ERR_OUT_OF_MEMORY);
    const char *e = insitu_last_error(NULL);
    CHECK_MSG(strstr(e, "for the 16 frame(s) [output] queue lets the background writer hold") &&
              strstr(e, "lower [output] queue"), "'%s'", e);
    CHECK(ctx == NULL);
    CHECK_EQ_INT(try_make(dir, 512, 512, "queue = 16", &ctx), INSITU_OK); /* foreground: no queue */
    insitu_destroy(&ctx);
    insitu__set_memory_budget(0);
}

static void params_checked(void)
{
    fresh_dir("params");
    insitu_context *ctx = NULL;
    CHECK_EQ_INT(try_make(dir, 8, 8, "write = later", &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "[output] write: expected foreground or background, got 'later'"),
              "'%s'", insitu_last_error(NULL));
    CHECK_EQ_INT(try_make(dir, 8, 8, "queue = 0", &ctx), INSITU_ERR_PARAMS);
    CHECK_MSG(strstr(insitu_last_error(NULL), "[output] queue: expected an integer from 1 to 64"), "'%s'",
              insitu_last_error(NULL));
    CHECK_EQ_INT(try_make(dir, 8, 8, "queue = 65", &ctx), INSITU_ERR_PARAMS);
    CHECK_EQ_INT(try_make(dir, 8, 8, "write = foreground\nqueue = 64", &ctx), INSITU_OK);
    insitu_destroy(&ctx);
}

CHECK_MAIN({"frames_match_foreground", frames_match_foreground}, {"queue_full_waits", queue_full_waits},
           {"destroy_finishes_queue", destroy_finishes_queue}, {"error_next_call", error_next_call},
           {"error_disable", error_disable}, {"file_size_limit", file_size_limit}, {"disk_full", disk_full},
           {"killed_mid_queue", killed_mid_queue}, {"fork_child", fork_child},
           {"thread_blocks_signals", thread_blocks_signals},
           {"memory_budget_counts_queue", memory_budget_counts_queue}, {"params_checked", params_checked})
