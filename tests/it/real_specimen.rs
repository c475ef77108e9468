//! A new specimen on the real backend (simulated Modbus devices): the plates go home, the
//! run pauses until the operator has emptied the box, the load cells are tared, and it pauses
//! again until the box is filled — the daemon can do neither on a real rig.

use biax_rig::ValidRig;

use crate::common::{self, OPERATOR, call, json, wait_for_run};
use crate::real_backend::{devices, rig_json, serve, start_daemon};

fn one_link_rig(addr: std::net::SocketAddr) -> ValidRig {
    crate::real_backend::real_rig(
        &format!("[real.links.sim]\ntcp = \"{addr}\"\n"),
        ["sim"; 4],
        "sim",
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_specimen_on_the_real_rig_waits_for_the_operator_to_empty_and_to_fill_the_box() {
    let devices = devices();
    let (addr, _) = serve(&devices).await;
    let d = start_daemon("real-specimen", one_link_rig(addr)).await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        common::take_control(&base);
        assert!(
            rig_json(&base)["specimen"].is_null(),
            "nothing is known of a real box at start"
        );
        let protocol = common::short_protocol(1.0);
        let (s, b) = call(
            "POST",
            &format!("{base}/api/v1/rig/specimen"),
            Some(OPERATOR),
            Some(&protocol),
        );
        assert_eq!(s, 201, "{b}");
        let id = json(&b)["id"].as_i64().unwrap();
        // The store commits events in batches: poll for them (by content, not by time).
        let events = || {
            call(
                "GET",
                &format!("{base}/api/v1/runs/{id}/events"),
                Some(OPERATOR),
                None,
            )
            .1
        };
        // Two pauses for the operator: empty the box (then the tare), fill it.
        for (wait, before) in [
            ("waiting for the operator: empty the box", None),
            (
                "waiting for the operator: fill the box",
                Some("tared lc1, lc2, lc3"),
            ),
        ] {
            let t0 = std::time::Instant::now();
            let mut text = events();
            while !(text.contains(wait) && rig_json(&base)["run"]["state"] == "paused") {
                assert!(t0.elapsed().as_secs() < 120, "never said {wait:?}: {text}");
                std::thread::sleep(std::time::Duration::from_millis(100));
                text = events();
            }
            if let Some(done) = before {
                assert!(text.contains(done), "{text}");
            }
            let (s, b) = call(
                "POST",
                &format!("{base}/api/v1/runs/{id}/resume"),
                Some(OPERATOR),
                None,
            );
            assert_eq!(s, 200, "{b}");
        }
        let run = wait_for_run(&base, id, 120.0);
        assert_eq!(run["state"], "done", "{run}");
        let r = rig_json(&base);
        assert_eq!(r["specimen"]["filled_by_run"], id, "{}", r["specimen"]);
        assert!(
            r["specimen"]["summary"]
                .as_str()
                .unwrap()
                .contains("filled by hand")
        );
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}
