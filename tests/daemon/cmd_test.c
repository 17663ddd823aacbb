/* cmd_test.c - the command protocol, in process: a daemon built in memory (as
 * tests/fuzz/fuzz_command.c builds one) and requests packed here. The validation cases
 * are derived from the daemon's own command table (cmd_info), so a new field cannot
 * escape them: for every command and field, a wrong type, a value out of range, NaN
 * and a missing required field each give their error code and name the field. */
#include "cmd.h"
#include "proto.h"
#include "tcase.h"

#include <inttypes.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>

static physd *world;

static const char test_cfg[] = "{\"arena\": {\"width\": 48, \"height\": 48}, \"setup\": "
                               "[{\"cmd\": \"add_blob\", \"x\": 24, \"y\": 24, \"n\": 200}],"
                               "\"commands\": {\"max_step\": 20, \"max_frame_bytes\": 4096},"
                               "\"telemetry\": {\"frame_max_bytes\": 4096}}";

static physd *build(uint64_t instance)
{
    ph_msg m;
    cfg_t *c = cfg_parse(test_cfg, strlen(test_cfg), "cmd_test", ".", &m);
    if (c)
        c->mode = CFG_LOCKSTEP;
    physd *d = c ? physd_create(c, instance, &m) : NULL;
    if (!d)
        abort();
    return d;
}

static void setup(void)
{
    if (!world)
        world = build(0x1234567890abcdefULL);
}

/* A request under construction: a map of up to 16 entries. */
typedef struct {
    msgpack_sbuffer sb;
    msgpack_packer pk;
} req;

static void req_start(req *q, const char *cmd, uint32_t extra)
{
    msgpack_sbuffer_init(&q->sb);
    msgpack_packer_init(&q->pk, &q->sb, msgpack_sbuffer_write);
    msgpack_pack_map(&q->pk, 1 + extra);
    proto_pack_str(&q->pk, "cmd");
    proto_pack_str(&q->pk, cmd);
}

/* reply holds one decoded reply. */
typedef struct {
    msgpack_sbuffer out; /* u's strings point into it */
    msgpack_unpacked u;
    bool ok;
    char error[32], field[48], message[300];
} reply;

static void run(req *q, reply *r)
{
    msgpack_sbuffer_init(&r->out);
    msgpack_sbuffer out = r->out;
    cmd_pending p = {0};
    if (!cmd_execute(world, "tester", q->sb.data, q->sb.size, &out, &p)) {
        for (uint64_t i = 0; i < p.remaining; i++)
            sim_step(world_sim(world->world));
        cmd_finish_step(world, &p, &out);
    }
    msgpack_sbuffer_destroy(&q->sb);
    msgpack_unpacked_init(&r->u);
    size_t off = 0;
    r->error[0] = r->field[0] = r->message[0] = 0;
    r->ok = false;
    if (msgpack_unpack_next(&r->u, out.data, out.size, &off) == MSGPACK_UNPACK_SUCCESS) {
        const msgpack_object *ok = proto_field(&r->u.data, "ok");
        r->ok = ok && ok->type == MSGPACK_OBJECT_BOOLEAN && ok->via.boolean;
        const msgpack_object *o;
        if ((o = proto_field(&r->u.data, "error")))
            proto_obj_str(o, r->error, sizeof r->error);
        if ((o = proto_field(&r->u.data, "field")))
            proto_obj_str(o, r->field, sizeof r->field);
        if ((o = proto_field(&r->u.data, "message")))
            proto_obj_str(o, r->message, sizeof r->message);
    }
    r->out = out;
}

static void done(reply *r)
{
    msgpack_unpacked_destroy(&r->u);
    msgpack_sbuffer_destroy(&r->out);
}

/* A value to pack for a field. */
typedef enum { V_STR, V_NUM, V_NAN, V_LIST, V_VALID, V_BOOL_AS_INT } vkind;

static void pack_valid(msgpack_packer *pk, const cmd_field *f)
{
    switch (f->type) {
    case CMD_NUM:
    case CMD_INT:
        /* inside the range: its middle if open, else lo when positive, else 1 or hi */
        msgpack_pack_double(pk, f->open   ? (f->lo + f->hi) / 2
                                : f->lo > 0 ? f->lo
                                : f->hi < 1 ? f->hi
                                            : 1);
        break;
    case CMD_STR:
        proto_pack_str(pk, "x");
        break;
    case CMD_BOOL:
        msgpack_pack_true(pk);
        break;
    default:
        msgpack_pack_nil(pk);
    }
}

static void pack_value(msgpack_packer *pk, const cmd_field *f, vkind k, double v)
{
    if (k == V_STR)
        proto_pack_str(pk, "a string");
    else if (k == V_NUM)
        msgpack_pack_double(pk, v);
    else if (k == V_NAN)
        msgpack_pack_double(pk, NAN);
    else if (k == V_LIST)
        msgpack_pack_array(pk, 0);
    else if (k == V_BOOL_AS_INT)
        msgpack_pack_int(pk, 1);
    else
        pack_valid(pk, f);
}

/* probe sends command `cmd` with field f set as asked and the other required fields
 * valid, and checks the error code and field. */
static void probe(const char *cmd, const cmd_field *fs, size_t n, const cmd_field *f, vkind k,
                  double v, const char *want)
{
    uint32_t extra = 1;
    for (size_t i = 0; i < n; i++)
        extra += fs[i].required && &fs[i] != f;
    req q;
    reply r;
    req_start(&q, cmd, extra);
    for (size_t i = 0; i < n; i++)
        if (fs[i].required && &fs[i] != f) {
            proto_pack_str(&q.pk, fs[i].name);
            pack_valid(&q.pk, &fs[i]);
        }
    proto_pack_str(&q.pk, f->name);
    pack_value(&q.pk, f, k, v);
    run(&q, &r);
    CHECKF(!r.ok && !strcmp(r.error, want) && !strcmp(r.field, f->name),
           "%s.%s (kind %d, %g): want %s naming the field, got %s field '%s': %s", cmd, f->name,
           (int)k, v, want, r.ok ? "ok" : r.error, r.field, r.message);
    done(&r);
}

/* missing sends command `cmd` with every required field but f. */
static void missing(const char *cmd, const cmd_field *fs, size_t n, const cmd_field *f)
{
    uint32_t extra = 0;
    for (size_t i = 0; i < n; i++)
        extra += fs[i].required && &fs[i] != f;
    req q;
    reply r;
    req_start(&q, cmd, extra);
    for (size_t i = 0; i < n; i++)
        if (fs[i].required && &fs[i] != f) {
            proto_pack_str(&q.pk, fs[i].name);
            pack_valid(&q.pk, &fs[i]);
        }
    run(&q, &r);
    CHECKF(!r.ok && !strcmp(r.error, "missing_field") && !strcmp(r.field, f->name),
           "%s without %s: got %s field '%s': %s", cmd, f->name, r.ok ? "ok" : r.error, r.field,
           r.message);
    done(&r);
}

static void test_table(void)
{
    setup();
    const cmd_field *fs;
    size_t n, cases = 0;
    const char *cmd;
    for (size_t c = 0; (cmd = cmd_info(c, &fs, &n)); c++) {
        for (size_t i = 0; i < n; i++) {
            const cmd_field *f = &fs[i];
            bool number = f->type == CMD_NUM || f->type == CMD_INT;
            if (f->type != CMD_ANY)
                probe(cmd, fs, n, f, f->type == CMD_STR ? V_NUM : V_STR, 1, "wrong_type"), cases++;
            if (f->type == CMD_POINTS || f->type == CMD_MAP || f->type == CMD_BOOL)
                probe(cmd, fs, n, f, f->type == CMD_MAP ? V_LIST : V_BOOL_AS_INT, 0, "wrong_type"),
                    cases++;
            if (number) {
                probe(cmd, fs, n, f, V_NAN, 0, "out_of_range"), cases++;
                if (f->hi < 9e18)
                    probe(cmd, fs, n, f, V_NUM, f->hi * 2 + 1, "out_of_range"), cases++;
                probe(cmd, fs, n, f, V_NUM, f->lo > -1e300 ? f->lo - 1 : -INFINITY,
                      "out_of_range"), cases++;
            }
            if (f->required)
                missing(cmd, fs, n, f), cases++;
        }
    }
    CHECKF(cases > 150, "only %zu cases", cases);
}

/* expect sends a request packed from alternating key / value descriptions: values are
 * "s:TEXT", "i:N", "d:X", "t" (true), "f" (false), "[]" (empty list). */
static void expect(const char *want, const char *field, const char *cmd, int npairs, ...)
{
    req q;
    reply r;
    va_list ap;
    req_start(&q, cmd, (uint32_t)npairs);
    va_start(ap, npairs);
    for (int i = 0; i < npairs; i++) {
        proto_pack_str(&q.pk, va_arg(ap, const char *));
        const char *v = va_arg(ap, const char *);
        if (v[0] == 's')
            proto_pack_str(&q.pk, v + 2);
        else if (v[0] == 'i')
            msgpack_pack_int64(&q.pk, strtoll(v + 2, NULL, 10));
        else if (v[0] == 'd')
            msgpack_pack_double(&q.pk, strtod(v + 2, NULL));
        else if (v[0] == 't')
            msgpack_pack_true(&q.pk);
        else if (v[0] == 'f')
            msgpack_pack_false(&q.pk);
        else
            msgpack_pack_array(&q.pk, 0);
    }
    va_end(ap);
    run(&q, &r);
    bool ok = want ? !r.ok && !strcmp(r.error, want) && !strcmp(r.field, field) : r.ok;
    CHECKF(ok, "%s: want %s field '%s', got %s field '%s': %s", cmd, want ? want : "ok", field,
           r.ok ? "ok" : r.error, r.field, r.message);
    done(&r);
}

static void test_uniform(void)
{
    setup();
    expect("out_of_range", "weight", "irradiate", 5, "x", "i:1", "y", "i:1", "w", "i:5", "h",
           "i:5", "weight", "d:1.5");
    expect("invalid_argument", "shape", "irradiate", 3, "shape", "s:point", "x", "i:1", "y", "i:1");
    expect("wrong_type", "points", "irradiate", 2, "shape", "s:polygon", "points", "s:abc");
    expect("wrong_type", "params", "set", 1, "params", "[]");
    expect("wrong_type", "value", "set", 2, "name", "s:oscillatory", "value", "i:1");
    expect(NULL, "", "set", 2, "name", "s:oscillatory", "value", "f");
    expect("limit_exceeded", "n", "step", 1, "n", "i:21");
    expect("invalid_argument", "owner", "clear", 1, "owner", "s:");
    expect("out_of_range", "x", "add_blob", 3, "n", "i:5", "x", "i:500", "y", "i:5");
    expect("out_of_range", "x", "attract", 2, "x", "i:-50", "y", "i:10");
    expect("missing_field", "h", "frame", 3, "x0", "i:0", "y0", "i:0", "w", "i:4");
    expect("out_of_range", "w", "frame", 4, "x0", "i:40", "y0", "i:0", "w", "i:20", "h", "i:4");
    expect("out_of_range", "downsample", "frame", 1, "downsample", "i:0");
    expect(NULL, "", "frame", 4, "x0", "i:0", "y0", "i:0", "w", "i:4", "h", "i:4");
}

/* place returns the id of a new stimulus placed by cmd with npairs numeric fields. */
static int64_t place(const char *cmd, int npairs, const char *k1, double v1, const char *k2,
                     double v2, const char *k3, double v3, const char *k4, double v4)
{
    req q;
    reply r;
    const char *k[] = {k1, k2, k3, k4};
    double v[] = {v1, v2, v3, v4};
    req_start(&q, cmd, (uint32_t)npairs);
    for (int i = 0; i < npairs; i++) {
        proto_pack_str(&q.pk, k[i]);
        msgpack_pack_double(&q.pk, v[i]);
    }
    run(&q, &r);
    const msgpack_object *id = proto_field(&r.u.data, "stimulus");
    bool got = r.ok && id && id->type == MSGPACK_OBJECT_POSITIVE_INTEGER;
    int64_t out = got ? (int64_t)id->via.u64 : -1;
    done(&r);
    return out;
}

static void test_change(void)
{
    setup();
    char id[32], light[32];
    snprintf(id, sizeof id, "i:%" PRId64, place("attract", 2, "x", 10, "y", 10, 0, 0, 0, 0));
    snprintf(light, sizeof light, "i:%" PRId64,
             place("irradiate", 4, "x", 1, "y", 1, "w", 5, "h", 5));
    expect("invalid_argument", "w", "change", 2, "stimulus", id, "w", "i:3");
    expect("invalid_argument", "r", "change", 2, "stimulus", id, "r", "i:3");
    expect("invalid_argument", "weight", "change", 2, "stimulus", id, "weight", "d:0.5");
    expect("invalid_argument", "value", "change", 2, "stimulus", light, "value", "i:3");
    expect("invalid_argument", "capacity", "change", 2, "stimulus", light, "capacity", "i:3");
    expect("invalid_argument", "r", "change", 2, "stimulus", light, "r", "i:3");
    expect("missing_field", "", "change", 1, "stimulus", id);
    expect(NULL, "", "change", 2, "stimulus", id, "radius", "i:3");
    expect(NULL, "", "change", 2, "stimulus", id, "r", "i:2"); /* a disc now */
    expect(NULL, "", "change", 2, "stimulus", light, "w", "i:8");
    expect("out_of_range", "x", "move", 3, "stimulus", id, "x", "i:-100", "y", "i:5");
    expect(NULL, "", "move", 3, "stimulus", light, "x", "i:-100", "y", "i:5"); /* lights may */
}

static void test_ids(void)
{
    setup();
    /* Ids start from the instance's base, are refused outside this instance's range, and
     * go on (not restart) after a reset. */
    int64_t a = place("attract", 2, "x", 10, "y", 10, 0, 0, 0, 0);
    uint32_t base = cmd_stim_base(world->instance);
    CHECKF(a > (int64_t)base && base > 0, "id %" PRId64 " base %u", a, base);
    expect("not_found", "stimulus", "move", 3, "stimulus", "i:1", "x", "i:5", "y", "i:5");
    expect("not_found", "stimulus", "remove", 1, "stimulus", "i:1");
    ph_msg m;
    CHECK(cmd_reset(world, 1, &m) == PH_OK);
    int64_t b = place("attract", 2, "x", 10, "y", 10, 0, 0, 0, 0);
    CHECKF(b > a, "after a reset: %" PRId64 " <= %" PRId64, b, a);
    /* The hash does not see the base: two instances, same commands, same state. */
    physd *keep = world;
    world = build(0xfedcba9876543210ULL);
    place("attract", 2, "x", 10, "y", 10, 0, 0, 0, 0);
    uint64_t h_other = sim_hash(world_sim(world->world));
    physd_destroy(world);
    world = keep;
    CHECK(cmd_reset(world, 1, &m) == PH_OK);
    place("attract", 2, "x", 10, "y", 10, 0, 0, 0, 0);
    CHECKF(sim_hash(world_sim(world->world)) == h_other, "hash depends on the instance");
}

static void test_instance_in_replies(void)
{
    setup();
    req q;
    reply r;
    req_start(&q, "status", 0);
    run(&q, &r);
    char s[32] = "";
    const msgpack_object *o = proto_field(&r.u.data, "instance");
    CHECK(o && proto_obj_str(o, s, sizeof s) && !strcmp(s, "1234567890abcdef"));
    done(&r);
    req_start(&q, "nonsense", 0);
    run(&q, &r);
    o = proto_field(&r.u.data, "instance");
    CHECK(!r.ok && o && proto_obj_str(o, s, sizeof s) && !strcmp(s, "1234567890abcdef"));
    done(&r);
}

static void test_interrupted(void)
{
    setup();
    cmd_pending p = {.remaining = 7};
    msgpack_sbuffer out;
    msgpack_sbuffer_init(&out);
    cmd_interrupt_step(world, &p, 3, "shutting down", &out);
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    CHECK(msgpack_unpack_next(&u, out.data, out.size, &off) == MSGPACK_UNPACK_SUCCESS);
    char e[32] = "";
    const msgpack_object *o = proto_field(&u.data, "error");
    const msgpack_object *n = proto_field(&u.data, "steps_done");
    CHECK(o && proto_obj_str(o, e, sizeof e) && !strcmp(e, "interrupted"));
    CHECK(n && n->type == MSGPACK_OBJECT_POSITIVE_INTEGER && n->via.u64 == 3);
    msgpack_unpacked_destroy(&u);
    msgpack_sbuffer_destroy(&out);
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {{"table", test_table},
                                  {"uniform", test_uniform},
                                  {"change", test_change},
                                  {"ids", test_ids},
                                  {"instance_in_replies", test_instance_in_replies},
                                  {"interrupted", test_interrupted},
                                  {NULL, NULL}};
    int rc = tcase_main(cases, argc, argv);
    physd_destroy(world);
    return rc;
}
