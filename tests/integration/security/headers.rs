//! Response headers a browser relies on: no type sniffing of any answer,
//! and a dashboard that cannot be framed nor have its base or forms moved.

use reqwest::Method;

use crate::support::app::App;

#[tokio::test]
async fn answers_are_not_sniffed_and_the_dashboard_is_not_framed() {
    let app = App::start(&[]);
    for path in ["/v1/analyses", "/healthz"] {
        let r = app.send(Method::GET, path, &[], "", None, None).await;
        assert_eq!(r.status, 200, "{path}");
        assert_eq!(r.headers["x-content-type-options"], "nosniff", "{path}");
    }
    // A route that is not there (not in openapi.yaml, so not through `send`).
    let r = app
        .client
        .get(format!("{}/v1/nothing", app.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    assert_eq!(r.headers()["x-content-type-options"], "nosniff");
    let r = app.send(Method::GET, "/", &[], "", None, None).await;
    let csp = r.headers["content-security-policy"].to_str().unwrap();
    for directive in [
        "frame-ancestors 'none'",
        "base-uri 'none'",
        "form-action 'self'",
    ] {
        assert!(csp.contains(directive), "{csp}");
    }
}
