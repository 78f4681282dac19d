# Genu on one machine. Real orthosis:  docker compose up
# Simulated orthosis (trainees, demos):
#   GENU_CAN_INTERFACE=remote GENU_CAN_CHANNEL=ws://127.0.0.1:54701/ docker compose --profile sim up
# Every service uses the host network: the controller must reach SocketCAN (can0), and the link
# between backend and controller stays on loopback. The backend listens on 127.0.0.1 only; the
# clinic network reaches it through `proxy` (Caddy, HTTPS on 443 with the clinic's certificate from
# GENU_TLS_DIR, default docker/tls; docs/security.md, "Behind Caddy"). The link's CURVE keys live in one volume that
# every service mounts (docs/safety.md, "The link"): made by whichever starts first, mode 0700.
services:
  backend:
    build:
      context: .
      dockerfile: docker/backend.Dockerfile
    command: ["genu", "serve", "--host", "127.0.0.1", "--port", "8000"]
    network_mode: host
    environment:
      GENU_DB_PATH: /data/genu.sqlite
      GENU_LINK_KEYS_DIR: /keys/link-keys
      # Behind `proxy`: its X-Forwarded-For / -Proto are believed from loopback only, and the
      # cookie is Secure with HSTS, as the browser sees HTTPS.
      GENU_TRUSTED_PROXIES: 127.0.0.1
      GENU_COOKIE_SECURE: "true"
    volumes:
      - genu-data:/data
      - genu-keys:/keys
    restart: unless-stopped

  proxy:
    image: caddy:2.10
    network_mode: host
    environment:
      GENU_SITE_ADDRESS: ${GENU_SITE_ADDRESS:-localhost}
    volumes:
      - ./docker/Caddyfile:/etc/caddy/Caddyfile:ro
      - ${GENU_TLS_DIR:-./docker/tls}:/etc/genu-tls:ro
      - genu-caddy:/data
    depends_on:
      - backend
    restart: unless-stopped

  controller:
    build:
      context: .
      dockerfile: docker/controller.Dockerfile
    command: ["genu", "controller"]
    network_mode: host
    environment:
      GENU_CAN_INTERFACE: ${GENU_CAN_INTERFACE:-socketcan}
      GENU_CAN_CHANNEL: ${GENU_CAN_CHANNEL:-can0}
      GENU_CAN_BITRATE: ${GENU_CAN_BITRATE:-1000000}
      GENU_CAN_NODE_ID: ${GENU_CAN_NODE_ID:-1}
      GENU_LINK_KEYS_DIR: /keys/link-keys
    volumes:
      - genu-calibration:/app/var/calibration
      - genu-keys:/keys
    restart: unless-stopped

  sim:
    profiles: ["sim"]
    build:
      context: .
      dockerfile: docker/controller.Dockerfile
    command: ["genu", "sim", "--port", "54701"]
    network_mode: host
    environment:
      GENU_LINK_KEYS_DIR: /keys/link-keys
    volumes:
      - genu-keys:/keys
    restart: unless-stopped

volumes:
  genu-data:
  genu-calibration:
  genu-keys:
  genu-caddy:
