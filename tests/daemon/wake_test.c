/* wake_test.c - the socket watcher (wake.c) on real pipes: it says when a descriptor
 * becomes readable after it was armed, stays quiet while none does, sees readiness that
 * came before it was armed, and stops when destroyed. */
#include "tcase.h"
#include "wake.h"

#include <time.h>
#include <unistd.h>

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* fired_within waits up to s seconds for the watcher to stop being quiet. */
static bool fired_within(const wake_t *w, double s)
{
    double until = now_s() + s;
    while (now_s() < until)
        if (!wake_quiet(w))
            return true;
    return !wake_quiet(w);
}

static void sleep_ms(int ms)
{
    struct timespec ts = {0, ms * 1000000L};
    nanosleep(&ts, NULL);
}

static void test_quiet_until_readable(void)
{
    int a[2], b[2];
    CHECK(pipe(a) == 0 && pipe(b) == 0);
    ph_msg m;
    int fds[2] = {a[0], b[0]};
    wake_t *w = wake_create(fds, 2, &m);
    CHECK(w != NULL);
    CHECK(!wake_quiet(w)); /* not armed yet: the loop must poll */
    wake_arm(w);
    CHECK(wake_quiet(w));
    sleep_ms(50);
    CHECK(wake_quiet(w)); /* nothing written: nothing seen */
    CHECK(write(b[1], "x", 1) == 1);
    CHECK(fired_within(w, 2.0));
    sleep_ms(20);
    CHECK(!wake_quiet(w)); /* it stays fired until armed again */
    /* Armed while the byte is still unread: the loop's poll would have read it, so a
     * descriptor still readable is news, at once. */
    wake_arm(w);
    CHECK(fired_within(w, 2.0));
    char c;
    CHECK(read(b[0], &c, 1) == 1);
    wake_arm(w);
    sleep_ms(50);
    CHECK(wake_quiet(w));
    CHECK(write(a[1], "y", 1) == 1); /* the other descriptor too */
    CHECK(fired_within(w, 2.0));
    wake_destroy(w);
    for (int i = 0; i < 2; i++)
        close(a[i]), close(b[i]);
}

/* Many rounds of arm, write, fire, read: no wake-up is lost in the races between the
 * loop's arming and the watcher's looking. */
static void test_no_lost_wakeups(void)
{
    int p[2];
    CHECK(pipe(p) == 0);
    ph_msg m;
    wake_t *w = wake_create(&p[0], 1, &m);
    int lost = 0;
    for (int i = 0; i < 2000 && !lost; i++) {
        wake_arm(w);
        CHECK(write(p[1], "z", 1) == 1);
        lost += !fired_within(w, 2.0);
        char c;
        CHECK(read(p[0], &c, 1) == 1);
    }
    CHECKF(lost == 0, "a wake-up lost");
    wake_destroy(w);
    close(p[0]), close(p[1]);
}

static void test_destroy_stops_the_thread(void)
{
    int p[2];
    CHECK(pipe(p) == 0);
    ph_msg m;
    for (int armed = 0; armed < 2; armed++) {
        wake_t *w = wake_create(&p[0], 1, &m);
        if (armed)
            wake_arm(w);
        double t = now_s();
        wake_destroy(w); /* joins: returns only when the watcher has stopped */
        CHECK(now_s() - t < 1.0);
    }
    wake_destroy(NULL);
    close(p[0]), close(p[1]);
}

static void test_bad_descriptor_counts(void)
{
    int fds[WAKE_MAX_FDS + 1] = {0};
    ph_msg m;
    CHECK(wake_create(fds, 0, &m) == NULL && strstr(m.text, "not 0"));
    CHECK(wake_create(fds, WAKE_MAX_FDS + 1, &m) == NULL && strstr(m.text, "descriptors"));
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {
        {"quiet_until_readable", test_quiet_until_readable},
        {"no_lost_wakeups", test_no_lost_wakeups},
        {"destroy_stops_the_thread", test_destroy_stops_the_thread},
        {"bad_descriptor_counts", test_bad_descriptor_counts},
        {NULL, NULL}};
    return tcase_main(cases, argc, argv);
}
