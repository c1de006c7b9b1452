/* main.c -- a consumer of an installed insitu: checks what needs no OpenGL.
 * Exit 0 when every check passes; each failed check prints what it got and wanted. */
#include <insitu.h>

#include <stdio.h>
#include <string.h>

static int failures = 0;

static void check(int ok, const char *what, const char *got)
{
    if (!ok) {
        fprintf(stderr, "consumer: FAILED: %s (got '%s')\n", what, got ? got : "(null)");
        failures++;
    }
}

int main(void)
{
    const char *version = insitu_version();
    int major = -1, minor = -1, patch = -1;
    insitu_version_numbers(&major, &minor, &patch);
    char expect[64];
    snprintf(expect, sizeof expect, "%d.%d.%d", major, minor, patch);
    check(version != NULL && version[0] != '\0', "insitu_version() is a non-empty string", version);
    check(major >= 0 && minor >= 0 && patch >= 0, "insitu_version_numbers() are set", expect);
    check(version != NULL && strcmp(version, expect) == 0,
          "insitu_version() matches insitu_version_numbers()", version);
    printf("consumer: insitu %s\n", version ? version : "(null)");

    const char *ok = insitu_result_string(INSITU_OK);
    const char *params = insitu_result_string(INSITU_ERR_PARAMS);
    const char *unknown = insitu_result_string((insitu_result)9999);
    check(ok != NULL && ok[0] != '\0', "insitu_result_string(INSITU_OK) is non-empty", ok);
    check(params != NULL && strstr(params, "PARAMS") != NULL,
          "insitu_result_string(INSITU_ERR_PARAMS) names it", params);
    check(ok != NULL && params != NULL && strcmp(ok, params) != 0,
          "INSITU_OK and INSITU_ERR_PARAMS have different strings", params);
    check(unknown != NULL, "insitu_result_string() of an unknown code is not NULL", unknown);

    /* A params text with an unknown key: insitu_create must refuse it with
     * INSITU_ERR_PARAMS and a message naming the source, before any OpenGL is needed. */
    insitu_desc desc;
    memset(&desc, 0, sizeof desc);
    desc.params_text = "[output]\nno_such_key = 1\n";
    desc.params_name = "consumer-bad.ini";
    insitu_context *ctx = NULL;
    insitu_result r = insitu_create(&desc, &ctx);
    const char *message = insitu_last_error(ctx);
    printf("consumer: bad params -> %s: %s\n", insitu_result_string(r), message ? message : "(null)");
    check(r == INSITU_ERR_PARAMS, "insitu_create with bad params returns INSITU_ERR_PARAMS",
          insitu_result_string(r));
    check(message != NULL && strstr(message, "consumer-bad.ini") != NULL,
          "the params error names params_name", message);
    insitu_destroy(&ctx);
    check(ctx == NULL, "insitu_destroy clears the handle", ctx ? "non-NULL" : "NULL");
    insitu_destroy(NULL);

    if (failures) {
        fprintf(stderr, "consumer: %d check(s) failed\n", failures);
        return 1;
    }
    printf("consumer: all checks passed\n");
    return 0;
}
