//! Routes are declared through [`Routes`], which also records them, so a
//! test can check every served route against openapi.yaml.

use axum::Router;
use axum::http::Method;
use axum::routing::MethodRouter;

use crate::service::state::AppState;

/// A router that remembers (method, path) of every route.
#[derive(Default)]
pub struct Routes {
    pub(super) router: Router<AppState>,
    pub(super) table: Vec<(String, String)>,
}

impl Routes {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn add(self, path: &str, methods: &[Method], route: MethodRouter<AppState>) -> Self {
        self.add_as(path, path, methods, route)
    }

    /// A route whose documented path differs from the router's pattern
    /// (`{name}.svg` is one path segment, captured whole by the router).
    pub fn add_as(
        mut self,
        documented: &str,
        path: &str,
        methods: &[Method],
        route: MethodRouter<AppState>,
    ) -> Self {
        self.table.extend(
            methods
                .iter()
                .map(|m| (m.as_str().to_owned(), documented.to_owned())),
        );
        self.router = self.router.route(path, route);
        self
    }

    pub fn merge(mut self, other: Routes) -> Self {
        self.table.extend(other.table);
        self.router = self.router.merge(other.router);
        self
    }
}
