/* wq_test.c - a browser's bounded queue (clients/web/wq.c): per-channel caps drop the
 * oldest of a channel, the byte and item bounds drop telemetry before control, control
 * that cannot fit is refused (the bridge then closes the connection), headroom kept. */
#include "tcase.h"
#include "wq.h"

#include <stdint.h>

static int chan_of_front(const wq *q)
{
    const wq_item *it = wq_front(q);
    return it ? it->chan : -99;
}

static void test_channel_cap(void)
{
    wq *q = wq_create(16, 64, 1 << 20);
    CHECK(wq_push(q, 0, 1, true, "h", 1, "frame1", 6));
    CHECK(wq_push(q, 3, 4, false, NULL, 0, "blobs", 5));
    CHECK(wq_push(q, 0, 1, true, "h", 1, "frame2", 6)); /* replaces frame1 */
    CHECK(wq_count(q) == 2 && wq_dropped(q) == 1);
    CHECK(chan_of_front(q) == 3);
    wq_pop(q);
    const wq_item *it = wq_front(q);
    CHECK(it && it->len == 7 && !memcmp(it->buf + 16, "hframe2", 7) && it->binary);
    wq_destroy(q);
}

static void test_bytes_bound(void)
{
    char big[1000];
    memset(big, 'x', sizeof big);
    wq *q = wq_create(0, 64, 3000);
    CHECK(wq_push(q, WQ_CONTROL, 0, false, NULL, 0, big, 1000));
    CHECK(wq_push(q, 1, 8, false, NULL, 0, big, 1000));
    CHECK(wq_push(q, 2, 8, false, NULL, 0, big, 1000));
    CHECK(wq_bytes(q) == 3000);
    /* telemetry makes room by dropping the oldest telemetry, never the control */
    CHECK(wq_push(q, 2, 8, false, NULL, 0, big, 1000));
    CHECK(wq_bytes(q) == 3000 && wq_dropped(q) == 1 && chan_of_front(q) == WQ_CONTROL);
    /* control makes room likewise */
    CHECK(wq_push(q, WQ_CONTROL, 0, false, NULL, 0, big, 1000));
    CHECK(wq_push(q, WQ_CONTROL, 0, false, NULL, 0, big, 1000));
    CHECK(wq_bytes(q) == 3000 && wq_dropped(q) == 3);
    /* a full queue of control refuses more control, and drops telemetry */
    CHECK(!wq_push(q, WQ_CONTROL, 0, false, NULL, 0, big, 1000));
    CHECK(wq_push(q, 1, 8, false, NULL, 0, big, 10) && wq_dropped(q) == 4);
    CHECK(wq_count(q) == 3);
    /* one message larger than the whole bound */
    char huge[4000] = {0};
    CHECK(wq_push(q, 1, 8, false, NULL, 0, huge, sizeof huge) && wq_dropped(q) == 5);
    wq_destroy(q);
}

static void test_items_bound(void)
{
    wq *q = wq_create(4, 8, 1 << 20);
    for (int i = 0; i < 100; i++)
        CHECK(wq_push(q, i % 3, 100, false, NULL, 0, "m", 1));
    CHECK(wq_count(q) == 8 && wq_dropped(q) == 92);
    for (int i = 0; i < 8; i++)
        wq_pop(q);
    CHECK(wq_count(q) == 0 && wq_bytes(q) == 0 && !wq_front(q));
    wq_pop(q); /* harmless when empty */
    wq_destroy(q);
    wq_destroy(NULL);
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {{"channel_cap", test_channel_cap},
                                  {"bytes_bound", test_bytes_bound},
                                  {"items_bound", test_items_bound},
                                  {NULL, NULL}};
    return tcase_main(cases, argc, argv);
}
